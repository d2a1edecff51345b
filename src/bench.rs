//! The benchmark: every method on every scenario of a suite, in parallel, deterministic per
//! seed. Reports success rate, path-length increase over the depth baseline (on the scenes
//! both solved), failures by motif and compute per frame.

use crate::config::Config;
use crate::sim::runner::{run, Method, RunResult};
use crate::sim::scenario::Scenario;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

#[derive(Clone, Debug, Serialize)]
pub struct MethodReport {
    pub name: String,
    /// The size the simulator rendered for its perception (`[sim]`, or `[sim.<flow>]`).
    pub render_px: [usize; 2],
    pub runs: usize,
    pub successes: usize,
    /// 0-1.
    pub success_rate: f64,
    /// Mean over scenes both this method and the depth baseline solved; None for the baseline
    /// itself or without common successes.
    pub path_length_increase_pct: Option<f64>,
    pub failures_by_motif: BTreeMap<String, usize>,
    pub mean_compute_ms_per_frame: f64,
    pub mean_time_s: f64,
    pub mean_min_clearance_m: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct BenchReport {
    pub seeds: [u64; 2],
    pub methods: Vec<MethodReport>,
    pub wall_time_s: f64,
    pub runs: Vec<RunResult>,
}

pub fn run_suite(cfg: &Config, seeds: std::ops::Range<u64>, methods: &[Method], threads: usize, progress: bool) -> BenchReport {
    let start = std::time::Instant::now();
    let scenarios: Vec<Scenario> = seeds.clone().map(Scenario::generate).collect();
    let jobs: Vec<(usize, Method)> = (0..scenarios.len()).flat_map(|i| methods.iter().map(move |m| (i, *m))).collect();
    let next = AtomicUsize::new(0);
    let results = Mutex::new(vec![None; jobs.len()]);
    let bar = if progress {
        ProgressBar::new(jobs.len() as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(ProgressStyle::with_template("{bar:40} {pos}/{len} runs  {elapsed} elapsed, eta {eta}  {msg}").expect("template"));
    if threads > 1 {
        // Each worker runs its own estimator: OpenCV's own thread pool on top would put more
        // threads than cores on the machine.
        if let Err(e) = opencv::core::set_num_threads(1) {
            tracing::warn!("could not set OpenCV's thread count: {e}");
        }
    }
    std::thread::scope(|s| {
        for _ in 0..threads.max(1) {
            s.spawn(|| loop {
                let j = next.fetch_add(1, Ordering::SeqCst);
                let Some(&(si, m)) = jobs.get(j) else { break };
                let r = run(&scenarios[si], cfg, m, None);
                bar.set_message(format!("{} {}", r.scenario, r.method));
                bar.inc(1);
                results.lock().expect("lock")[j] = Some(r);
            });
        }
    });
    bar.finish();
    let runs: Vec<RunResult> = results
        .into_inner()
        .expect("lock")
        .into_iter()
        .map(|r| r.expect("every job ran"))
        .collect();
    let base_len: BTreeMap<&str, f64> = runs
        .iter()
        .filter(|r| r.method == Method::DepthBaseline.name() && r.outcome.is_success())
        .map(|r| (r.scenario.as_str(), r.path_length_m))
        .collect();
    let methods_out = methods
        .iter()
        .map(|m| {
            let name = m.name();
            let mine: Vec<&RunResult> = runs.iter().filter(|r| r.method == name).collect();
            let successes = mine.iter().filter(|r| r.outcome.is_success()).count();
            let mut failures = BTreeMap::new();
            for r in &mine {
                if let Some(k) = r.outcome.failed_motif() {
                    *failures.entry(k).or_insert(0) += 1;
                }
            }
            let incs: Vec<f64> = if *m == Method::DepthBaseline {
                vec![]
            } else {
                mine.iter()
                    .filter(|r| r.outcome.is_success())
                    .filter_map(|r| base_len.get(r.scenario.as_str()).map(|b| 100.0 * (r.path_length_m - b) / b))
                    .collect()
            };
            let n = mine.len().max(1) as f64;
            let sim = m.sim_config(cfg);
            MethodReport {
                name,
                render_px: [sim.render_width_px, sim.render_height_px],
                runs: mine.len(),
                successes,
                success_rate: successes as f64 / n,
                path_length_increase_pct: (!incs.is_empty()).then(|| incs.iter().sum::<f64>() / incs.len() as f64),
                failures_by_motif: failures,
                mean_compute_ms_per_frame: mine.iter().map(|r| r.compute_ms_per_frame).sum::<f64>() / n,
                mean_time_s: mine.iter().map(|r| r.time_s).sum::<f64>() / n,
                mean_min_clearance_m: mine.iter().map(|r| r.min_clearance_m).sum::<f64>() / n,
            }
        })
        .collect();
    BenchReport {
        seeds: [seeds.start, seeds.end],
        methods: methods_out,
        wall_time_s: start.elapsed().as_secs_f64(),
        runs,
    }
}

pub fn markdown(r: &BenchReport) -> String {
    let mut s = String::new();
    s.push_str("| method | success rate % | path length increase % | failures by motif | compute ms/frame | mean time s | mean min clearance m |\n");
    s.push_str("|---|---|---|---|---|---|---|\n");
    for m in &r.methods {
        let fails = if m.failures_by_motif.is_empty() {
            "-".to_string()
        } else {
            m.failures_by_motif
                .iter()
                .map(|(k, v)| format!("{k}: {v}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        s.push_str(&format!(
            "| {} | {:.0} ({}/{}) | {} | {} | {:.2} | {:.1} | {:.2} |\n",
            m.name,
            100.0 * m.success_rate,
            m.successes,
            m.runs,
            match (m.name == Method::DepthBaseline.name(), m.path_length_increase_pct) {
                (true, _) => "(reference)".to_string(),
                (false, Some(p)) => format!("{p:.2}"),
                (false, None) => "- (no common successes)".to_string(),
            },
            fails,
            m.mean_compute_ms_per_frame,
            m.mean_time_s,
            m.mean_min_clearance_m
        ));
    }
    s
}
