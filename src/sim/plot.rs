//! Top-down trajectory plot (SVG), like the paper's Fig. 5: obstacles, the gap wall with its
//! hole's extent, thrown-object paths and the vehicle path.

use super::runner::{Event, RunResult};
use super::scenario::{Motif, Scenario, StaticObstacle};
use std::fmt::Write;

pub fn svg(s: &Scenario, runs: &[&RunResult]) -> String {
    let c = &s.corridor;
    let scale = 60.0;
    let pad = 30.0;
    let (w, h) = (c.length_m * scale + 2.0 * pad, c.width_m * scale + 2.0 * pad + 40.0);
    // Corridor x to the right, y (right of the axis) downward, like a map seen from above.
    let px = |x: f64| pad + x * scale;
    let py = |y: f64| pad + (y + c.width_m / 2.0) * scale;
    let mut o = String::new();
    let _ = writeln!(
        o,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w:.0}" height="{h:.0}" viewBox="0 0 {w:.0} {h:.0}">"#
    );
    let _ = writeln!(o, r##"<rect width="100%" height="100%" fill="#ffffff"/>"##);
    let _ = writeln!(
        o,
        r##"<rect x="{}" y="{}" width="{}" height="{}" fill="#f4f7f0" stroke="#555" stroke-dasharray="4 3"/>"##,
        px(0.0),
        py(-c.width_m / 2.0),
        c.length_m * scale,
        c.width_m * scale
    );
    let _ = writeln!(
        o,
        r##"<line x1="{0}" y1="{1}" x2="{0}" y2="{2}" stroke="#2a2" stroke-width="2"/>"##,
        px(c.goal_distance_m),
        py(-c.width_m / 2.0),
        py(c.width_m / 2.0)
    );
    for m in &s.motifs {
        match m {
            Motif::StaticObstacles { obstacles } => {
                for ob in obstacles {
                    match ob {
                        StaticObstacle::Tree { x_m, y_m, radius_m, .. } => {
                            let _ = writeln!(
                                o,
                                r##"<circle cx="{}" cy="{}" r="{}" fill="#8b5a2b"/>"##,
                                px(*x_m),
                                py(*y_m),
                                radius_m * scale
                            );
                        }
                        StaticObstacle::Box {
                            x_m,
                            y_m,
                            length_m,
                            width_m,
                            yaw_deg,
                            ..
                        } => {
                            let _ = writeln!(
                                o,
                                r##"<rect x="{}" y="{}" width="{}" height="{}" fill="#777" transform="rotate({} {} {})"/>"##,
                                px(x_m - length_m / 2.0),
                                py(y_m - width_m / 2.0),
                                length_m * scale,
                                width_m * scale,
                                yaw_deg,
                                px(*x_m),
                                py(*y_m)
                            );
                        }
                    }
                }
            }
            Motif::GapWall { x_m, hole_y_m, .. } => {
                let (lo, hi) = hole_y_m
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), y| (lo.min(*y), hi.max(*y)));
                let _ = writeln!(
                    o,
                    r##"<line x1="{0}" y1="{1}" x2="{0}" y2="{2}" stroke="#a55" stroke-width="5"/>"##,
                    px(*x_m),
                    py(-c.width_m / 2.0),
                    py(lo)
                );
                let _ = writeln!(
                    o,
                    r##"<line x1="{0}" y1="{1}" x2="{0}" y2="{2}" stroke="#a55" stroke-width="5"/>"##,
                    px(*x_m),
                    py(hi),
                    py(c.width_m / 2.0)
                );
            }
            Motif::Dynamic { throws } => {
                for t in throws {
                    let _ = writeln!(
                        o,
                        r##"<circle cx="{}" cy="{}" r="4" fill="none" stroke="#33f"/>"##,
                        px(t.from[0]),
                        py(t.from[1])
                    );
                }
            }
        }
    }
    let colours = ["#e00", "#f90", "#0a0", "#09c", "#a0a", "#333"];
    for (i, r) in runs.iter().enumerate() {
        let col = colours[i % colours.len()];
        for tp in &r.throw_paths {
            let pts: Vec<String> = tp.iter().map(|p| format!("{:.1},{:.1}", px(p.x), py(p.y))).collect();
            if pts.len() > 1 {
                let _ = writeln!(
                    o,
                    r##"<polyline points="{}" fill="none" stroke="#33f" stroke-dasharray="5 4"/>"##,
                    pts.join(" ")
                );
            }
        }
        let pts: Vec<String> = r.trajectory.iter().map(|p| format!("{:.1},{:.1}", px(p.x), py(p.y))).collect();
        let _ = writeln!(
            o,
            r##"<polyline points="{}" fill="none" stroke="{col}" stroke-width="2"/>"##,
            pts.join(" ")
        );
        for e in &r.events {
            if let Event::Dodge { position, .. } = e {
                let _ = writeln!(
                    o,
                    r##"<circle cx="{}" cy="{}" r="5" fill="{col}" fill-opacity="0.4"/>"##,
                    px(position[0]),
                    py(position[1])
                );
            }
        }
        let label = format!(
            "{}: {:?}, path {:.2} m",
            r.method,
            r.outcome.failed_motif().unwrap_or_else(|| "success".into()),
            r.path_length_m
        );
        let _ = writeln!(
            o,
            r##"<text x="{}" y="{}" font-family="sans-serif" font-size="13" fill="{col}">{}</text>"##,
            pad,
            h - 25.0 + 14.0 * i as f64 - 14.0 * (runs.len() as f64 - 1.0),
            label
        );
    }
    let _ = writeln!(
        o,
        r##"<text x="{}" y="18" font-family="sans-serif" font-size="14">{} (top view; start left, goal line green)</text>"##,
        pad, s.name
    );
    o.push_str("</svg>\n");
    o
}
