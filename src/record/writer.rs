//! The [`Recorder`]: a handle any driver (sim, sitl, fly) calls from its control path, and a
//! writer thread that encodes (PNG / JPEG / base64 / JSON) and writes the MCAP file.
//!
//! Nothing here blocks the caller: messages go through an unbounded channel, and camera frames
//! are admitted only while fewer than [`RecordOptions::max_queued_frames`] are waiting. A frame
//! over that bound is dropped and counted; telemetry, setpoints, decisions and perception
//! inputs are always queued. A write error stops the writer; the caller learns it from
//! [`Recorder::finish`] (and [`RecordHandle::failed`]), never through a panic.
//!
//! The file is chunked and compressed. Each chunk is assembled in memory and written whole,
//! so a file cut off mid-write holds only complete chunks before the cut, which
//! [`super::reader`] reads.

use super::flow_input::{self, FlowInput};
use super::replay::{DecisionRecord, NavigatorRecord};
use super::schema::{self, nanos, Time};
use super::Topic;
use crate::control::pilot::Pilot;
use crate::control::setpoint::Setpoint;
use crate::control::supervisor::Decision;
use crate::control::VehicleState;
use crate::perception::detector::Threat;
use crate::perception::free_space::FreeSpace;
use opencv::core::{Mat, Vector};
use opencv::prelude::*;
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::Arc;
use std::thread::JoinHandle;

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("cannot create recording {path}: {source}. Fix: check that the folder exists and is writable")]
    Create { path: String, source: std::io::Error },
    #[error("writing recording {path} failed: {message}. Fix: check free disk space; the file is readable up to the last complete chunk")]
    Write { path: String, message: String },
    #[error("the recorder's writer thread stopped unexpectedly; the file is readable up to the last complete chunk")]
    WriterGone,
}

/// How camera frames are stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImageFormat {
    /// `foxglove.RawImage` (mono8 / rgb8): lossless, largest, cheapest to encode.
    Raw,
    /// `foxglove.CompressedImage` PNG: lossless (DIS replay from frames is exact).
    Png,
    /// `foxglove.CompressedImage` JPEG, quality 90: smallest, lossy.
    Jpeg,
}

/// Chunk compression.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Compression {
    Zstd,
    Lz4,
    None,
}

#[derive(Clone, Debug)]
pub struct RecordOptions {
    pub image_format: ImageFormat,
    /// Camera frames waiting for the writer beyond this are dropped (and counted), or waited
    /// for with [`RecordOptions::wait_when_full`].
    pub max_queued_frames: usize,
    /// Virtual-time drivers (the simulator) run faster than real time and would drop frames
    /// that a real camera never delivers that fast: they wait for the writer instead, so the
    /// recording is complete. Real-time drivers keep this false: the control path never waits.
    pub wait_when_full: bool,
    pub compression: Compression,
    /// Uncompressed bytes per chunk: the most a cut-off file loses (plus what the operating
    /// system had not written).
    pub chunk_size_bytes: u64,
    /// Threads encoding camera frames (PNG / JPEG / base64), beside the one writing the file.
    pub encoder_threads: usize,
}

impl Default for RecordOptions {
    fn default() -> Self {
        Self {
            // JPEG keeps up with 640x480 at 30 fps on a loaded 2-core machine; PNG may not
            // (docs/RECORDING.md).
            image_format: ImageFormat::Jpeg,
            max_queued_frames: 8,
            wait_when_full: false,
            compression: Compression::Zstd,
            chunk_size_bytes: 1 << 20,
            encoder_threads: 2,
        }
    }
}

/// What a recording wrote, reported by [`Recorder::finish`].
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RecordStats {
    /// Messages written per topic.
    pub messages: BTreeMap<String, u64>,
    /// Camera frames dropped because the writer was behind.
    pub frames_dropped: u64,
    /// Camera frames that could not be encoded (also not written).
    pub frames_failed: u64,
    /// Size of the finished file.
    pub bytes: u64,
}

impl RecordStats {
    pub fn total_messages(&self) -> u64 {
        self.messages.values().sum()
    }

    /// One line for the end of a recorded run.
    pub fn describe(&self, path: &Path) -> String {
        format!(
            "recording: {} ({} bytes, {} messages, {} camera frames dropped)",
            path.display(),
            self.bytes,
            self.total_messages(),
            self.frames_dropped
        )
    }
}

/// A camera frame on its way to an encoder thread.
struct RawFrame {
    t: f64,
    width: u32,
    height: u32,
    channels: u8,
    data: Vec<u8>,
}

enum Item {
    FlowInput(Box<FlowInput>),
    Metadata {
        name: String,
        entries: BTreeMap<String, String>,
    },
    Bytes {
        topic: Topic,
        t: f64,
        data: Vec<u8>,
    },
    /// Messages that belong together (a MAVLink frame raw and decoded): all or none recorded.
    Batch(Vec<(Topic, f64, Vec<u8>)>),
    Finish,
}

struct Shared {
    queued_frames: AtomicUsize,
    frames_dropped: AtomicU64,
    frames_failed: AtomicU64,
    failed: AtomicBool,
}

/// A cheap, cloneable, `Send` handle for the control path. Every call returns at once.
#[derive(Clone)]
pub struct RecordHandle {
    tx: Sender<Item>,
    /// To the encoder threads; `None` tells one to stop.
    frames: Sender<Option<RawFrame>>,
    shared: Arc<Shared>,
    max_frames: usize,
    wait_when_full: bool,
}

/// Direction of a MAVLink frame, from the companion computer's side.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// From the autopilot.
    In,
    /// To the autopilot.
    Out,
}

impl RecordHandle {
    fn send(&self, item: Item) {
        // A send fails only when the writer stopped (its error is reported by `finish`).
        if self.tx.send(item).is_err() {
            self.shared.failed.store(true, Ordering::Relaxed);
        }
    }

    /// Whether the writer has stopped on an error (messages are no longer recorded).
    pub fn failed(&self) -> bool {
        self.shared.failed.load(Ordering::Relaxed)
    }

    /// Camera frames dropped so far.
    pub fn frames_dropped(&self) -> u64 {
        self.shared.frames_dropped.load(Ordering::Relaxed)
    }

    /// A camera frame, row-major, `channels` (1 = mono, 3 = RGB) bytes a pixel, captured at `t`.
    /// Returns false when it was dropped because the writer is behind.
    pub fn camera_frame(&self, t: f64, width: usize, height: usize, channels: usize, data: &[u8]) -> bool {
        loop {
            let q = self.shared.queued_frames.fetch_add(1, Ordering::AcqRel);
            if q < self.max_frames {
                break;
            }
            self.shared.queued_frames.fetch_sub(1, Ordering::AcqRel);
            if !self.wait_when_full || self.failed() {
                self.shared.frames_dropped.fetch_add(1, Ordering::Relaxed);
                return false;
            }
            std::thread::sleep(std::time::Duration::from_micros(200));
        }
        let n = (width * height * channels).min(data.len());
        let frame = RawFrame {
            t,
            width: width as u32,
            height: height as u32,
            channels: channels as u8,
            data: data[..n].to_vec(),
        };
        if self.frames.send(Some(frame)).is_err() {
            self.shared.failed.store(true, Ordering::Relaxed);
        }
        true
    }

    /// The exact input of one perception step (also drawn as `/flow/image` and
    /// `/flow/uncertainty`). Logged at the flow's time. Never dropped.
    pub fn perception_input(&self, input: FlowInput) {
        self.send(Item::FlowInput(Box::new(input)));
    }

    /// [`Self::perception_input`], with free space's flow from `free_space.baseline_frames`
    /// frames back to this one (and the camera's motion over that span) where there is one:
    /// that goes first, on `/perception/long_input`, so replay holds it for the frame's input.
    /// Never dropped.
    pub fn perception_inputs(&self, input: FlowInput, long: Option<FlowInput>) {
        if let Some(l) = long {
            self.send(Item::Bytes {
                topic: Topic::LongPerceptionInput,
                t: l.flow.t,
                data: flow_input::encode(&l),
            });
        }
        self.perception_input(input);
    }

    /// A metadata record (written between chunks; the writer starts a new chunk after it).
    pub fn metadata(&self, name: &str, entries: BTreeMap<String, String>) {
        self.send(Item::Metadata {
            name: name.to_string(),
            entries,
        });
    }

    /// Already-encoded bytes on `topic` (replay passes recorded messages through).
    pub fn raw(&self, topic: Topic, t: f64, data: &[u8]) {
        self.send(Item::Bytes {
            topic,
            t,
            data: data.to_vec(),
        });
    }

    /// One control step of the core at `now`: `/control/decision` (what replay compares) and
    /// `/control/navigator`. What reached the vehicle goes to [`RecordHandle::setpoint`].
    pub fn decision(&self, now: f64, decision: &Decision, pilot: &Pilot) {
        self.json(
            Topic::Decision,
            now,
            &DecisionRecord {
                now,
                decision: decision.clone(),
            },
        );
        self.json(
            Topic::Navigator,
            now,
            &NavigatorRecord {
                now,
                phase: pilot.phase(),
                phase_name: pilot.phase().map(|p| p.name().to_string()),
                iterations: pilot.iterations(),
                dodges: pilot.dodges(),
            },
        );
    }

    /// A setpoint that left for the vehicle (`/control/setpoint`): in the simulator the core's,
    /// onboard what the safety guard let through (or its hover) and the link wrote.
    pub fn setpoint(&self, now: f64, sp: &Setpoint) {
        self.json(Topic::Setpoint, now, sp);
    }

    /// Any serialisable message as JSON on `topic` at `t`. Never dropped.
    pub fn json<T: Serialize + ?Sized>(&self, topic: Topic, t: f64, msg: &T) {
        match serde_json::to_vec(msg) {
            Ok(data) => self.send(Item::Bytes { topic, t, data }),
            // Serialising our own types cannot fail (no maps with non-string keys); if it ever
            // does, the message is replaced by the reason rather than silently lost.
            Err(e) => self.json(topic, t, &serde_json::json!({"serialisation_error": e.to_string()})),
        }
    }

    /// What perception found for the flow at `t`, as Foxglove image annotations: the free-space
    /// contour (green line loop) and centre (green circle), the threat box (red).
    pub fn annotations(&self, t: f64, free: Option<&FreeSpace>, threat: Option<&Threat>) {
        self.json(Topic::Annotations, t, &annotations(t, free, threat));
    }

    /// Vehicle state as JSON, and as `foxglove.PoseInFrame` and `foxglove.FrameTransform`
    /// (NED world frame `ned`, body `base_link`).
    pub fn vehicle_state(&self, s: &VehicleState) {
        self.json(Topic::VehicleState, s.t, s);
        let p = s.position_ned_m;
        let position = schema::Vector3 { x: p.x, y: p.y, z: p.z };
        let orientation = schema::Quaternion::from(&s.attitude);
        let ts = Time::from_secs(s.t);
        self.json(
            Topic::Pose,
            s.t,
            &schema::PoseInFrame {
                timestamp: ts,
                frame_id: "ned".into(),
                pose: schema::Pose { position, orientation },
            },
        );
        self.json(
            Topic::Transform,
            s.t,
            &schema::FrameTransform {
                timestamp: ts,
                parent_frame_id: "ned".into(),
                child_frame_id: "base_link".into(),
                translation: position,
                rotation: orientation,
            },
        );
    }

    /// One MAVLink frame exactly as sent or received at `t` (companion clock) on
    /// `/mavlink/{in,out}/raw`, and decoded (any serialisable form of it) on `/mavlink/{in,out}`:
    /// both are recorded, or neither (after [`Recorder::finish`]).
    pub fn mavlink<T: Serialize + ?Sized>(&self, dir: Direction, t: f64, frame: &[u8], decoded: &T) {
        let (raw_topic, topic) = match dir {
            Direction::In => (Topic::MavlinkInRaw, Topic::MavlinkIn),
            Direction::Out => (Topic::MavlinkOutRaw, Topic::MavlinkOut),
        };
        let json = serde_json::to_vec(decoded)
            .unwrap_or_else(|e| serde_json::to_vec(&serde_json::json!({"serialisation_error": e.to_string()})).unwrap_or_default());
        self.send(Item::Batch(vec![(raw_topic, t, frame.to_vec()), (topic, t, json)]));
    }
}

/// Builds the `foxglove.ImageAnnotations` for one percept.
pub fn annotations(t: f64, free: Option<&FreeSpace>, threat: Option<&Threat>) -> schema::ImageAnnotations {
    use schema::{CircleAnnotation, Color, KeyValuePair, Point2, PointsAnnotation};
    let ts = Time::from_secs(t);
    let mut a = schema::ImageAnnotations::empty(ts);
    if let Some(f) = free {
        a.points.push(PointsAnnotation {
            timestamp: ts,
            kind: schema::POINTS_LINE_LOOP,
            points: f
                .contour
                .iter()
                .map(|p| Point2 {
                    x: f64::from(p[0]) + 0.5,
                    y: f64::from(p[1]) + 0.5,
                })
                .collect(),
            outline_color: Color::GREEN,
            outline_colors: vec![],
            fill_color: Color::CLEAR,
            thickness: 1.0,
            metadata: vec![
                KeyValuePair::new("kind", "free_space"),
                KeyValuePair::new("area_fraction", format!("{:.4}", f.area_fraction)),
            ],
        });
        a.circles.push(CircleAnnotation {
            timestamp: ts,
            position: Point2 {
                x: f.centre_px[0],
                y: f.centre_px[1],
            },
            diameter: 4.0,
            thickness: 1.0,
            fill_color: Color::GREEN,
            outline_color: Color::GREEN,
            metadata: vec![KeyValuePair::new("kind", "free_space_centre")],
        });
    }
    if let Some(th) = threat {
        let [c0, r0, c1, r1] = th.bbox_px.map(|x| x as f64);
        let corners = [(c0, r0), (c1 + 1.0, r0), (c1 + 1.0, r1 + 1.0), (c0, r1 + 1.0)];
        a.points.push(PointsAnnotation {
            timestamp: ts,
            kind: schema::POINTS_LINE_LOOP,
            points: corners.iter().map(|&(x, y)| Point2 { x, y }).collect(),
            outline_color: Color::RED,
            outline_colors: vec![],
            fill_color: Color::CLEAR,
            thickness: 1.0,
            metadata: vec![KeyValuePair::new("kind", "threat")],
        });
    }
    a
}

/// Owns the writer thread. Derefs to a [`RecordHandle`]; clone that for other tasks.
pub struct Recorder {
    handle: RecordHandle,
    thread: Option<JoinHandle<Result<RecordStats, RecordError>>>,
    encoders: Vec<JoinHandle<()>>,
}

impl std::ops::Deref for Recorder {
    type Target = RecordHandle;
    fn deref(&self) -> &RecordHandle {
        &self.handle
    }
}

impl Recorder {
    /// Creates `path` and starts the writer. `metadata` goes into the file's `minnav` metadata
    /// record (config, model hash, scenario, ...), written first so a cut-off file keeps it.
    pub fn create(path: &Path, opts: RecordOptions, metadata: BTreeMap<String, String>) -> Result<Self, RecordError> {
        let file = File::create(path).map_err(|source| RecordError::Create {
            path: path.display().to_string(),
            source,
        })?;
        let shared = Arc::new(Shared {
            queued_frames: AtomicUsize::new(0),
            frames_dropped: AtomicU64::new(0),
            frames_failed: AtomicU64::new(0),
            failed: AtomicBool::new(false),
        });
        let (tx, rx) = channel();
        let (frames, frames_rx) = channel::<Option<RawFrame>>();
        let frames_rx = Arc::new(std::sync::Mutex::new(frames_rx));
        let format = opts.image_format;
        let mut encoders = Vec::new();
        for i in 0..opts.encoder_threads.max(1) {
            let (rx, tx, sh) = (frames_rx.clone(), tx.clone(), shared.clone());
            let spawned = std::thread::Builder::new()
                .name(format!("mcap-encode-{i}"))
                .spawn(move || encode_loop(format, &rx, &tx, &sh));
            match spawned {
                Ok(h) => encoders.push(h),
                Err(source) => {
                    return Err(RecordError::Create {
                        path: "(encoder thread)".into(),
                        source,
                    })
                }
            }
        }
        let max_frames = opts.max_queued_frames.max(1);
        let wait_when_full = opts.wait_when_full;
        let path = path.to_path_buf();
        let sh = shared.clone();
        let thread = std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || {
                let r = write_loop(file, &path, opts, metadata, rx);
                if r.is_err() {
                    sh.failed.store(true, Ordering::Relaxed);
                }
                r
            })
            .map_err(|source| RecordError::Create {
                path: "(writer thread)".into(),
                source,
            })?;
        Ok(Self {
            handle: RecordHandle {
                tx,
                frames,
                shared,
                max_frames,
                wait_when_full,
            },
            thread: Some(thread),
            encoders,
        })
    }

    /// A handle for another task.
    pub fn handle(&self) -> RecordHandle {
        self.handle.clone()
    }

    /// Writes what is queued, the summary and footer, and closes the file. Messages sent
    /// through other handles after this call are not recorded.
    pub fn finish(mut self) -> Result<RecordStats, RecordError> {
        self.stop_encoders();
        self.handle.send(Item::Finish);
        let thread = self.thread.take().ok_or(RecordError::WriterGone)?;
        let mut stats = thread.join().map_err(|_| RecordError::WriterGone)??;
        stats.frames_dropped = self.handle.frames_dropped();
        stats.frames_failed += self.handle.shared.frames_failed.load(Ordering::Relaxed);
        Ok(stats)
    }

    /// Lets the encoders finish the frames queued before this, so they precede the footer.
    fn stop_encoders(&mut self) {
        for _ in &self.encoders {
            let _ = self.handle.frames.send(None);
        }
        for e in self.encoders.drain(..) {
            let _ = e.join();
        }
    }
}

/// An encoder thread: camera frames to the JSON of their Foxglove message, on to the writer.
fn encode_loop(format: ImageFormat, rx: &std::sync::Mutex<Receiver<Option<RawFrame>>>, tx: &Sender<Item>, shared: &Shared) {
    loop {
        // A poisoned lock means another encoder panicked; stop too (frames then count as dropped).
        let next = match rx.lock() {
            Ok(r) => r.recv(),
            Err(_) => return,
        };
        let Ok(Some(f)) = next else { return };
        match encode_image(format, f.t, f.width, f.height, f.channels, &f.data) {
            Ok(data) => {
                if tx
                    .send(Item::Bytes {
                        topic: Topic::CameraImage,
                        t: f.t,
                        data,
                    })
                    .is_err()
                {
                    shared.failed.store(true, Ordering::Relaxed);
                }
            }
            Err(_) => {
                shared.frames_failed.fetch_add(1, Ordering::Relaxed);
            }
        }
        shared.queued_frames.fetch_sub(1, Ordering::AcqRel);
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        // Not finished explicitly (an early return or unwinding): still close the file properly.
        if let Some(t) = self.thread.take() {
            self.stop_encoders();
            self.handle.send(Item::Finish);
            let _ = t.join();
        }
    }
}

/// The writer thread: owns the MCAP writer and the encoders.
struct Sink {
    w: mcap::Writer<File>,
    path: PathBuf,
    image_format: ImageFormat,
    channels: HashMap<Topic, u16>,
    sequence: HashMap<Topic, u32>,
    stats: RecordStats,
}

impl Sink {
    fn err(&self, e: impl std::fmt::Display) -> RecordError {
        RecordError::Write {
            path: self.path.display().to_string(),
            message: e.to_string(),
        }
    }

    fn channel(&mut self, topic: Topic) -> Result<u16, RecordError> {
        if let Some(&id) = self.channels.get(&topic) {
            return Ok(id);
        }
        let schema_id = match topic.schema_name(self.image_format) {
            Some(name) => {
                let doc = schema::foxglove_json_schema(name).unwrap_or_else(|| schema::minnav_json_schema(name));
                let bytes = serde_json::to_vec(&doc).map_err(|e| self.err(e))?;
                self.w.add_schema(name, "jsonschema", &bytes).map_err(|e| self.err(e))?
            }
            None => 0,
        };
        let id = self
            .w
            .add_channel(schema_id, topic.name(), topic.message_encoding(), &BTreeMap::new())
            .map_err(|e| self.err(e))?;
        self.channels.insert(topic, id);
        Ok(id)
    }

    fn write(&mut self, topic: Topic, t: f64, data: &[u8]) -> Result<(), RecordError> {
        let channel_id = self.channel(topic)?;
        let seq = self.sequence.entry(topic).or_insert(0);
        *seq = seq.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: *seq,
            log_time: nanos(t),
            publish_time: nanos(t),
        };
        self.w.write_to_known_channel(&header, data).map_err(|e| self.err(e))?;
        *self.stats.messages.entry(topic.name().to_string()).or_insert(0) += 1;
        Ok(())
    }

    fn flow(&mut self, input: &FlowInput) -> Result<(), RecordError> {
        let t = input.flow.t;
        self.write(Topic::PerceptionInput, t, &flow_input::encode(input))?;
        let (rgb, mono) = flow_images(input, t);
        for (topic, img, channels) in [(Topic::FlowImage, rgb, 3), (Topic::FlowUncertainty, mono, 1)] {
            match encode_image(ImageFormat::Png, t, img.width, img.height, channels, &img.data) {
                Ok(json) => self.write(topic, t, &json)?,
                Err(_) => self.stats.frames_failed += 1,
            }
        }
        Ok(())
    }
}

fn write_loop(
    file: File,
    path: &Path,
    opts: RecordOptions,
    metadata: BTreeMap<String, String>,
    rx: Receiver<Item>,
) -> Result<RecordStats, RecordError> {
    let compression = match opts.compression {
        Compression::Zstd => Some(mcap::Compression::Zstd),
        Compression::Lz4 => Some(mcap::Compression::Lz4),
        Compression::None => None,
    };
    let err = |e: mcap::McapError| RecordError::Write {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let w = mcap::WriteOptions::new()
        .compression(compression)
        .chunk_size(Some(opts.chunk_size_bytes))
        // Chunks are assembled in memory and written whole: a cut-off file ends in whole chunks.
        .disable_seeking(true)
        .library(format!("minnav {}", env!("CARGO_PKG_VERSION")))
        .create(file)
        .map_err(err)?;
    let mut sink = Sink {
        w,
        path: path.to_path_buf(),
        image_format: opts.image_format,
        channels: HashMap::new(),
        sequence: HashMap::new(),
        stats: RecordStats::default(),
    };
    sink.w
        .write_metadata(&mcap::records::Metadata {
            name: "minnav".into(),
            metadata,
        })
        .map_err(err)?;
    // Runs until Finish, or until every handle is gone.
    while let Ok(item) = rx.recv() {
        match item {
            Item::FlowInput(f) => sink.flow(&f)?,
            Item::Metadata { name, entries } => sink
                .w
                .write_metadata(&mcap::records::Metadata { name, metadata: entries })
                .map_err(err)?,
            Item::Bytes { topic, t, data } => sink.write(topic, t, &data)?,
            Item::Batch(items) => {
                for (topic, t, data) in items {
                    sink.write(topic, t, &data)?;
                }
            }
            Item::Finish => break,
        }
    }
    sink.w.finish().map_err(err)?;
    let file = sink.w.into_inner();
    file.sync_all().map_err(|e| RecordError::Write {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    sink.stats.bytes = file.metadata().map(|m| m.len()).unwrap_or(0);
    Ok(sink.stats)
}

/// Encodes one camera frame as the JSON of its Foxglove message.
fn encode_image(format: ImageFormat, t: f64, width: u32, height: u32, channels: u8, data: &[u8]) -> Result<Vec<u8>, opencv::Error> {
    let ts = Time::from_secs(t);
    let encoding = if channels == 3 { "rgb8" } else { "mono8" };
    let json = match format {
        ImageFormat::Raw => serde_json::to_vec(&schema::RawImage {
            timestamp: ts,
            frame_id: "camera".into(),
            width,
            height,
            encoding: encoding.into(),
            step: width * u32::from(channels),
            data: data.to_vec(),
        }),
        ImageFormat::Png | ImageFormat::Jpeg => {
            let ch = i32::from(channels.max(1));
            let flat = Mat::new_rows_cols_with_data(height as i32, width as i32 * ch, data)?;
            let mut mat = flat.reshape(ch, height as i32)?.try_clone()?;
            if channels == 3 {
                let mut bgr = Mat::default();
                opencv::imgproc::cvt_color(&mat, &mut bgr, opencv::imgproc::COLOR_RGB2BGR, 0)?;
                mat = bgr;
            }
            let (ext, params, name): (_, &[i32], _) = match format {
                // No compression level: OpenCV then takes its speed-tuned path (the SUB filter
                // on every row, zlib level 1, RLE). Naming a level, even 1, makes libpng try
                // every filter on every row, which costs several times more (docs/RECORDING.md).
                ImageFormat::Png => (".png", &[], "png"),
                _ => (".jpg", &[opencv::imgcodecs::IMWRITE_JPEG_QUALITY, 90], "jpeg"),
            };
            let mut buf: Vector<u8> = Vector::new();
            if !opencv::imgcodecs::imencode(ext, &mat, &mut buf, &Vector::from_slice(params))? {
                return Err(opencv::Error::new(opencv::core::StsError, format!("{name} encoding failed")));
            }
            serde_json::to_vec(&schema::CompressedImage {
                timestamp: ts,
                frame_id: "camera".into(),
                data: buf.to_vec(),
                format: name.into(),
            })
        }
    };
    json.map_err(|e| opencv::Error::new(opencv::core::StsError, e.to_string()))
}

/// Flow drawn for people: at most this many columns (downsampled by an integer stride).
const FLOW_IMAGE_MAX_WIDTH: usize = 160;
/// Flow magnitude shown at full brightness, pixels over the frame interval (flow resolution).
const FLOW_FULL_SCALE_PX: f32 = 4.0;
/// Uncertainty shown white, pixels.
const SIGMA_FULL_SCALE_PX: f32 = 4.0;

/// The colour-coded flow (hue = direction, brightness = magnitude) and the uncertainty
/// (brightness = sigma), downsampled, as `foxglove.RawImage`.
pub fn flow_images(input: &FlowInput, t: f64) -> (schema::RawImage, schema::RawImage) {
    let f = &input.flow;
    let stride = f.width.div_ceil(FLOW_IMAGE_MAX_WIDTH).max(1);
    let (w, h) = (f.width.div_ceil(stride), f.height.div_ceil(stride));
    let mut rgb = Vec::with_capacity(3 * w * h);
    let mut mono = Vec::with_capacity(w * h);
    for r in 0..h {
        for c in 0..w {
            let i = (r * stride) * f.width + c * stride;
            let (u, v) = (f.u.get(i).copied().unwrap_or(0.0), f.v.get(i).copied().unwrap_or(0.0));
            let mag = (u.hypot(v) / FLOW_FULL_SCALE_PX).clamp(0.0, 1.0);
            let hue = (v.atan2(u).to_degrees() + 360.0) % 360.0;
            rgb.extend_from_slice(&hsv_to_rgb(
                if hue.is_finite() { hue } else { 0.0 },
                if mag.is_finite() { mag } else { 0.0 },
            ));
            let s = f
                .sigma_u
                .get(i)
                .copied()
                .unwrap_or(0.0)
                .max(f.sigma_v.get(i).copied().unwrap_or(0.0));
            mono.push(((s / SIGMA_FULL_SCALE_PX).clamp(0.0, 1.0) * 255.0).round() as u8);
        }
    }
    let img = |encoding: &str, step: usize, data: Vec<u8>| schema::RawImage {
        timestamp: Time::from_secs(t),
        frame_id: "camera".into(),
        width: w as u32,
        height: h as u32,
        encoding: encoding.into(),
        step: step as u32,
        data,
    };
    (img("rgb8", 3 * w, rgb), img("mono8", w, mono))
}

/// Full saturation; `hue` in degrees, `value` in 0..1.
fn hsv_to_rgb(hue: f32, value: f32) -> [u8; 3] {
    let h = hue / 60.0;
    let x = value * (1.0 - (h % 2.0 - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (value, x, 0.0),
        1 => (x, value, 0.0),
        2 => (0.0, value, x),
        3 => (0.0, x, value),
        4 => (x, 0.0, value),
        _ => (value, 0.0, x),
    };
    [r, g, b].map(|c| (c * 255.0).round() as u8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_frames_are_lossless_and_jpeg_frames_close() {
        let (w, h) = (64usize, 48usize);
        // Gradients with a little pseudo-random texture.
        let px = |i: usize, ch: usize| (((i % w) * 3 + (i / w) * 2 + ch * 40 + (i * 7919) % 5) % 256) as u8;
        let gray: Vec<u8> = (0..w * h).map(|i| px(i, 0)).collect();
        let rgb: Vec<u8> = (0..w * h * 3).map(|k| px(k / 3, k % 3)).collect();
        for (channels, data) in [(1u8, &gray), (3, &rgb)] {
            for format in [ImageFormat::Png, ImageFormat::Jpeg] {
                let json = encode_image(format, 1.0, w as u32, h as u32, channels, data).unwrap();
                let msg: schema::CompressedImage = serde_json::from_slice(&json).unwrap();
                let flag = if channels == 1 {
                    opencv::imgcodecs::IMREAD_GRAYSCALE
                } else {
                    opencv::imgcodecs::IMREAD_COLOR
                };
                let mut mat = opencv::imgcodecs::imdecode(&Vector::<u8>::from_slice(&msg.data), flag).unwrap();
                if channels == 3 {
                    let mut rgb = Mat::default();
                    opencv::imgproc::cvt_color(&mat, &mut rgb, opencv::imgproc::COLOR_BGR2RGB, 0).unwrap();
                    mat = rgb;
                }
                let back = mat.data_bytes().unwrap();
                assert_eq!(back.len(), data.len());
                match format {
                    ImageFormat::Png => assert_eq!(back, &data[..], "PNG is lossless ({channels} channels)"),
                    _ => {
                        assert_eq!(msg.format, "jpeg");
                        let err = back.iter().zip(data.iter()).map(|(a, b)| f64::from(a.abs_diff(*b))).sum::<f64>() / data.len() as f64;
                        assert!(err < 6.0, "JPEG stays near the pixels: mean error {err}");
                    }
                }
            }
        }
    }

    #[test]
    fn hue_wheel_and_brightness() {
        assert_eq!(hsv_to_rgb(0.0, 1.0), [255, 0, 0]);
        assert_eq!(hsv_to_rgb(120.0, 1.0), [0, 255, 0]);
        assert_eq!(hsv_to_rgb(240.0, 0.5), [0, 0, 128]);
        assert_eq!(hsv_to_rgb(90.0, 0.0), [0, 0, 0]);
    }

    #[test]
    fn annotations_outline_free_space_and_threat() {
        let free = FreeSpace {
            t: 1.0,
            centre: nalgebra::Vector2::zeros(),
            centre_px: [10.0, 20.0],
            area_fraction: 0.1,
            inner_radius_px: 3.0,
            inner_radius_norm: 0.1,
            contour: vec![[0, 0], [4, 0], [4, 4]],
            threshold_px: 0.5,
            boundary_depth_m: None,
        };
        let threat = Threat {
            t: 1.0,
            centre: nalgebra::Vector2::zeros(),
            image_velocity: nalgebra::Vector2::zeros(),
            area_fraction: 0.01,
            bbox_px: [2, 3, 5, 7],
        };
        let a = annotations(1.0, Some(&free), Some(&threat));
        assert_eq!(a.points.len(), 2);
        assert_eq!(a.points[0].points.len(), 3);
        assert_eq!(a.points[0].outline_color, schema::Color::GREEN);
        assert_eq!(a.circles[0].position, schema::Point2 { x: 10.0, y: 20.0 });
        // The box covers pixels 2..=5 x 3..=7: corners on pixel edges.
        let xs: Vec<f64> = a.points[1].points.iter().map(|p| p.x).collect();
        let ys: Vec<f64> = a.points[1].points.iter().map(|p| p.y).collect();
        assert_eq!(xs, vec![2.0, 6.0, 6.0, 2.0]);
        assert_eq!(ys, vec![3.0, 3.0, 8.0, 8.0]);
        assert!(annotations(1.0, None, None).points.is_empty());
    }
}
