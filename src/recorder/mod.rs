//! rosbag2-compatible MCAP bags: the node and the headless runner record every topic they
//! publish into a bag directory exactly as `ros2 bag record -s mcap -o DIR` writes it.
//!
//! # Layout
//! ```text
//! DIR/DIR_0.mcap      (DIR_1.mcap, DIR_2.mcap ... when split at `max_file_size` or
//!                      `max_file_duration`; every file a complete MCAP, all listed in
//!                      metadata.yaml's `relative_file_paths` and `files`)
//! DIR/metadata.yaml   rosbag2 metadata version 9, ros_distro jazzy
//! ```
//! Each MCAP file: profile `ros2`; one schema per type (encoding `ros2msg`, the root `.msg` then
//! each dependency after a line of 80 `=` and `MSG: pkg/Type`); one channel per topic (full
//! topic name, message encoding `cdr`, metadata `offered_qos_profiles` (version-9 YAML string)
//! and `topic_type_hash` (RIHS01)); messages as CDR with the 4-byte encapsulation header; before
//! the summary a metadata record `rosbag2` holding `serialized_metadata` (the bag metadata as
//! YAML, as rosbag2's `update_metadata` writes it). Chunks are closed (and the file flushed) at
//! least every [`BagConfig::flush_interval`] (default 1 s), so a process killed hard loses at
//! most that much: the closed chunks are readable by any streaming MCAP reader.
//!
//! # Threads and back-pressure
//! [`Recorder::start`] opens the bag synchronously (so an unwritable path shows in
//! [`Recorder::status`] at once) and moves the writer to its own thread, fed through a bounded
//! queue (messages and bytes). [`Recorder::record`] serialises the message on the caller's
//! thread (one copy of the payload) and never blocks: when the queue is full it drops the
//! message and counts it. [`Recorder::add_topic`] and [`Recorder::finish`] may wait for the
//! queue (they are rare).
//!
//! # Time stamps
//! The caller passes both times, in nanoseconds ([`Stamps`]). rosbag2 sets `log_time` to the
//! time the recorder received the message (its node clock: wall time, or `/clock` with
//! `--use-sim-time`) and `publish_time` to the DDS source timestamp. Our choice:
//! - the node: [`Stamps::live`]: `log_time` = wall clock at `record()` (as `ros2 bag record`
//!   without `--use-sim-time`, so `ros2 bag play` replays at the pace it was recorded),
//!   `publish_time` = the simulation time the message describes;
//! - the headless runner: [`Stamps::simulated_at`]: both = the wall clock at the start of the
//!   run + simulation time (a headless run has no meaningful wall pace; replay then runs at
//!   simulated pace), or [`Stamps::simulated`] without the offset (times from 0, used by tests).
//!
//! `starting_time` and `duration` in `metadata.yaml` come from `log_time`, as in rosbag2.
//!
//! # Faults
//! An unwritable directory, a full disk or any I/O error puts the recorder into
//! [`RecorderState::Failed`] with a message naming the path and the OS error (with its errno,
//! e.g. `No space left on device (os error 28)`); it stops writing and counts every later
//! message as dropped. The caller goes on. The broken file is ended as a readable MCAP: cut back
//! to its last closed chunk, then every message written since (held in memory until its chunk
//! reaches the file: at most `max(2 x chunk_size, 8 MiB)` of data, a flush is forced there) is
//! appended as an unchunked Message record while the disk takes it, then a DataEnd and a footer
//! without summary; messages are given back from the end until that tail and `metadata.yaml`
//! (counting exactly what the MCAP holds) fit. On a full disk the bag thus keeps everything up
//! to the failure less what the disk cannot hold (the tail and a `metadata.yaml` page); no
//! temporary file is left. Readers read such a file non-indexed (rosbags, `mcap` streaming).
//!
//! # Example (the headless runner)
//! ```no_run
//! use otm_sim::msgs::{Header, PointCloud2, Time};
//! use otm_sim::recorder::{BagConfig, QosProfile, Recorder, Stamps};
//! let recorder = Recorder::start(BagConfig::new("bags/run1"));
//! let points = recorder.add_topic::<PointCloud2>("/otm_sim/material_points", QosProfile::reliable(1));
//! let t = 0.5; // simulation time [s]
//! let cloud = PointCloud2::from_columns(
//!     Header { stamp: Time::from_seconds(t), frame_id: "world".into() },
//!     &[("x", &[0.0][..]), ("y", &[0.0][..]), ("z", &[0.0][..])],
//! ).unwrap();
//! recorder.record(&points, &cloud, Stamps::simulated(t));
//! let summary = recorder.finish().expect("bag written");
//! println!("{} messages", summary.message_count);
//! ```

mod metadata;
mod qos;
mod reader;
mod writer;

use std::collections::BTreeMap;
use std::marker::PhantomData;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use crate::msgs::{DiagnosticStatus, KeyValue, RosMessage, diagnostic_level};

pub use metadata::{BagMetadata, FileInfo, TopicInfo};
pub use qos::{Durability, History, Liveliness, QosProfile, Reliability, qos_yaml_string};
pub use reader::{BagMessage, BagReader};

use writer::{BagWriter, TopicSpec};

/// Chunk compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Compression {
    /// Uncompressed chunks.
    None,
    /// LZ4 frames.
    Lz4,
    /// Zstandard.
    Zstd,
}

impl Compression {
    fn to_mcap(self) -> Option<mcap::Compression> {
        match self {
            Self::None => None,
            Self::Lz4 => Some(mcap::Compression::Lz4),
            Self::Zstd => Some(mcap::Compression::Zstd),
        }
    }
}

/// Storage presets, modelled on rosbag2's MCAP presets (`--storage-preset-profile`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preset {
    /// rosbag2's default: chunks of 768 KiB, uncompressed, no chunk CRC.
    None,
    /// rosbag2's `fastwrite` (unchunked, no CRCs); we keep chunks, which the crash guarantee
    /// and the readers' indexes need, and drop every CRC: the cheapest write.
    Fastwrite,
    /// rosbag2's `zstd_fast`: zstd at its fastest level, no chunk CRC.
    ZstdFast,
    /// rosbag2's `zstd_small`: zstd at its slowest level (19), 4 MiB chunks, chunk CRCs. Far
    /// slower than a 30 Hz stream of large clouds needs (see `benches/recorder.rs`).
    ZstdSmall,
    /// Not a rosbag2 preset: LZ4 chunks of 768 KiB, no chunk CRC (the node's default).
    Lz4,
}

impl Preset {
    /// The preset's name as on the command line / in parameters.
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Fastwrite => "fastwrite",
            Self::ZstdFast => "zstd_fast",
            Self::ZstdSmall => "zstd_small",
            Self::Lz4 => "lz4",
        }
    }

    /// Parses a preset name.
    pub fn from_name(name: &str) -> Result<Self, RecorderError> {
        [
            Self::None,
            Self::Fastwrite,
            Self::ZstdFast,
            Self::ZstdSmall,
            Self::Lz4,
        ]
        .into_iter()
        .find(|p| p.name() == name)
        .ok_or_else(|| RecorderError::UnknownPreset {
            name: name.to_owned(),
        })
    }

    /// The storage settings of this preset.
    pub fn settings(self) -> StorageSettings {
        let base = StorageSettings {
            compression: Compression::None,
            compression_level: 0,
            chunk_size: 768 * 1024,
            chunk_crc: false,
            max_file_size: None,
            max_file_duration: None,
        };
        match self {
            Self::None | Self::Fastwrite => base,
            Self::ZstdFast => StorageSettings {
                compression: Compression::Zstd,
                compression_level: 1,
                ..base
            },
            Self::ZstdSmall => StorageSettings {
                compression: Compression::Zstd,
                compression_level: 19,
                chunk_size: 4 * 1024 * 1024,
                chunk_crc: true,
                ..base
            },
            Self::Lz4 => StorageSettings {
                compression: Compression::Lz4,
                ..base
            },
        }
    }
}

/// How the MCAP files are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StorageSettings {
    /// Chunk compression.
    pub compression: Compression,
    /// Compression level, 0 = the library default.
    pub compression_level: u32,
    /// Target uncompressed chunk size \[bytes\]; a chunk also closes at every flush.
    pub chunk_size: u64,
    /// Compute chunk and data-section CRCs.
    pub chunk_crc: bool,
    /// Split into a new file once the current one has reached this size \[bytes\]
    /// (`ros2 bag record --max-bag-size`); `None` = never.
    pub max_file_size: Option<u64>,
    /// Split into a new file once the current one spans this much log time \[ns\]
    /// (`ros2 bag record --max-bag-duration`); `None` = never.
    pub max_file_duration: Option<u64>,
}

/// Everything needed to start a recorder.
#[derive(Debug, Clone)]
pub struct BagConfig {
    /// The bag directory (`ros2 bag record -o DIR`); created, must not exist or be empty.
    pub dir: PathBuf,
    /// MCAP settings.
    pub storage: StorageSettings,
    /// Longest time a written message may stay in an open chunk \[s\] (default 1 s).
    pub flush_interval: Duration,
    /// Queue bound in messages (default 1024).
    pub queue_messages: usize,
    /// Queue bound in bytes of serialised data (default 256 MiB).
    pub queue_bytes: u64,
    /// `custom_data` of `metadata.yaml`.
    pub custom_data: BTreeMap<String, String>,
    /// QoS of topics that [`Recorder::record_named`] meets for the first time (others get
    /// [`QosProfile::default`]).
    pub topic_qos: BTreeMap<String, QosProfile>,
}

impl BagConfig {
    /// Defaults: [`Preset::Lz4`], no split, 1 s flush, 1024 messages / 256 MiB queue.
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self {
            dir: dir.into(),
            storage: Preset::Lz4.settings(),
            flush_interval: Duration::from_secs(1),
            queue_messages: 1024,
            queue_bytes: 256 << 20,
            custom_data: BTreeMap::new(),
            topic_qos: BTreeMap::new(),
        }
    }

    /// The same with the settings of `preset` (keeping the split limits).
    pub fn preset(mut self, preset: Preset) -> Self {
        let (size, duration) = (self.storage.max_file_size, self.storage.max_file_duration);
        self.storage = preset.settings();
        self.storage.max_file_size = size;
        self.storage.max_file_duration = duration;
        self
    }

    /// The same with a split duration (log time spanned by one file).
    pub fn max_file_duration(mut self, duration: Option<Duration>) -> Self {
        self.storage.max_file_duration =
            duration.map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX));
        self
    }

    /// The same with a split size \[bytes\].
    pub fn max_file_size(mut self, bytes: Option<u64>) -> Self {
        self.storage.max_file_size = bytes;
        self
    }
}

/// The two times of a recorded message \[ns\] (see the module docs for the choice).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stamps {
    /// rosbag2's `recv_timestamp` / MCAP `log_time` \[ns\].
    pub log_time: u64,
    /// rosbag2's `send_timestamp` / MCAP `publish_time` \[ns\].
    pub publish_time: u64,
}

fn seconds_to_nanos(t: f64) -> u64 {
    // Negative and NaN times clamp to 0 (MCAP times are unsigned).
    (t * 1e9).round().max(0.0) as u64
}

impl Stamps {
    /// Wall clock now [ns since the Unix epoch].
    pub fn wall_now() -> u64 {
        SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64)
    }

    /// The node: log time = wall clock now, publish time = simulation time `sim_time` \[s\].
    pub fn live(sim_time: f64) -> Self {
        Self {
            log_time: Self::wall_now(),
            publish_time: seconds_to_nanos(sim_time),
        }
    }

    /// The headless runner with a real date: both times = `epoch` (e.g. [`Stamps::wall_now`] at
    /// the start of the run) \[ns\] + simulation time `sim_time` \[s\], so that `ros2 bag info`
    /// shows when the run was made and replay runs at simulated pace.
    pub fn simulated_at(epoch: u64, sim_time: f64) -> Self {
        let t = epoch.saturating_add(seconds_to_nanos(sim_time));
        Self {
            log_time: t,
            publish_time: t,
        }
    }

    /// The headless runner: both times = simulation time `sim_time` \[s\].
    pub fn simulated(sim_time: f64) -> Self {
        let t = seconds_to_nanos(sim_time);
        Self {
            log_time: t,
            publish_time: t,
        }
    }
}

/// A recorder failure. Messages name the path and the OS error.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    /// An I/O operation failed.
    #[error("cannot {op} {}: {source}", path.display())]
    Io {
        /// What was attempted.
        op: &'static str,
        /// On what.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The MCAP writer failed for a reason other than I/O.
    #[error("MCAP writer failed on {}: {message}", path.display())]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The mcap error.
        message: String,
    },
    /// The bag directory exists and is not empty.
    #[error("bag directory {} already exists and is not empty", path.display())]
    Exists {
        /// The directory.
        path: PathBuf,
    },
    /// The bag path cannot name a bag.
    #[error("bad bag path {}: {reason}", path.display())]
    BadPath {
        /// The path.
        path: PathBuf,
        /// Why.
        reason: &'static str,
    },
    /// A topic name added again with another type.
    #[error("topic {topic} is recorded as {existing}, cannot add it as {requested}")]
    TopicType {
        /// The topic.
        topic: String,
        /// Its type.
        existing: String,
        /// The other type.
        requested: String,
    },
    /// A type without a definition in [`crate::msgs::DEFINITIONS`] (no schema, no hash).
    #[error("cannot record {topic}: no definition of type {type_name} in msgs::DEFINITIONS")]
    UnknownType {
        /// The topic.
        topic: String,
        /// The type.
        type_name: String,
    },
    /// A preset name that does not exist.
    #[error("unknown storage preset '{name}' (none, fastwrite, zstd_fast, zstd_small, lz4)")]
    UnknownPreset {
        /// The name given.
        name: String,
    },
    /// The recorder failed earlier; the reason as reported then.
    #[error("recorder failed: {reason}")]
    Failed {
        /// The original error message.
        reason: String,
    },
    /// The bag was already finished.
    #[error("bag already finished")]
    Finished,
    /// A bag could not be read.
    #[error("cannot read bag {}: {reason}", path.display())]
    Read {
        /// The file or directory.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

/// What the recorder is doing.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RecorderState {
    /// Writing.
    Recording,
    /// Stopped by an error (the message names the path and the OS error).
    Failed(String),
    /// [`Recorder::finish`] completed the bag.
    Finished,
}

/// A snapshot of the recorder for `/diagnostics`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecorderStatus {
    /// State.
    pub state: RecorderState,
    /// The bag directory.
    pub dir: PathBuf,
    /// Messages handed to the writer \[1\].
    pub messages_written: u64,
    /// Bytes that reached the files \[bytes\].
    pub bytes_written: u64,
    /// Messages dropped: queue full, or after a failure \[1\].
    pub dropped: u64,
    /// Messages waiting in the queue \[1\].
    pub queued_messages: u64,
    /// Bytes waiting in the queue \[bytes\].
    pub queued_bytes: u64,
}

impl RecorderStatus {
    /// A `diagnostic_msgs/DiagnosticStatus` named `otm_sim: recorder`: ERROR when failed (with
    /// the reason), WARN when messages were dropped, else OK.
    pub fn to_diagnostic(&self, hardware_id: &str) -> DiagnosticStatus {
        let (level, message) = match &self.state {
            RecorderState::Failed(reason) => (diagnostic_level::ERROR, reason.clone()),
            _ if self.dropped > 0 => (
                diagnostic_level::WARN,
                format!(
                    "recorder fell behind: dropped {} messages (queue full)",
                    self.dropped
                ),
            ),
            RecorderState::Recording => (diagnostic_level::OK, "recording".to_owned()),
            RecorderState::Finished => (diagnostic_level::OK, "finished".to_owned()),
        };
        let kv = |key: &str, value: String| KeyValue {
            key: key.to_owned(),
            value,
        };
        DiagnosticStatus {
            level,
            name: "otm_sim: recorder".to_owned(),
            message,
            hardware_id: hardware_id.to_owned(),
            values: vec![
                kv("bag", self.dir.display().to_string()),
                kv("messages written", self.messages_written.to_string()),
                kv("bytes written [B]", self.bytes_written.to_string()),
                kv("dropped messages", self.dropped.to_string()),
                kv("queued messages", self.queued_messages.to_string()),
                kv("queued bytes [B]", self.queued_bytes.to_string()),
            ],
        }
    }
}

/// A typed handle of a recorded topic.
#[derive(Debug)]
pub struct Topic<M> {
    index: usize,
    _type: PhantomData<fn(&M)>,
}

impl<M> Clone for Topic<M> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<M> Copy for Topic<M> {}

impl<M> Topic<M> {
    /// The untyped id, for [`Recorder::record_cdr`].
    pub fn id(&self) -> TopicId {
        TopicId(self.index)
    }
}

/// An untyped topic id.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TopicId(usize);

enum Command {
    AddTopic(TopicSpec),
    Message {
        topic: usize,
        stamps: Stamps,
        data: Vec<u8>,
    },
    Finish(mpsc::Sender<Result<BagMetadata, String>>),
}

#[derive(Default)]
struct Shared {
    state: Mutex<Option<String>>,
    stopped: AtomicBool,
    finished: AtomicBool,
    written: AtomicU64,
    bytes: AtomicU64,
    dropped: AtomicU64,
    queued: AtomicU64,
    queued_bytes: AtomicU64,
    topic_count: std::sync::atomic::AtomicUsize,
}

impl Shared {
    fn fail(&self, reason: String) {
        let mut state = self.state.lock().unwrap_or_else(PoisonError::into_inner);
        if state.is_none() {
            *state = Some(reason);
        }
        self.stopped.store(true, Ordering::SeqCst);
    }
}

/// The recorder: a bag writer on its own thread. `Send + Sync`: share it by reference or `Arc`.
pub struct Recorder {
    tx: SyncSender<Command>,
    shared: Arc<Shared>,
    dir: PathBuf,
    queue_bytes: u64,
    topic_qos: BTreeMap<String, QosProfile>,
    topics: Mutex<Vec<(String, String)>>,
    thread: Mutex<Option<JoinHandle<()>>>,
    summary: Mutex<Option<Result<BagMetadata, String>>>,
}

impl Recorder {
    /// Creates the bag directory and its first file, and starts the writer thread. Never fails:
    /// a bag that cannot be created gives a recorder in [`RecorderState::Failed`].
    pub fn start(config: BagConfig) -> Self {
        let shared = Arc::new(Shared::default());
        let (tx, rx) = mpsc::sync_channel(config.queue_messages.max(1));
        let writer = match BagWriter::create(&config.dir, config.storage, config.custom_data) {
            Ok(w) => Some(w),
            Err(e) => {
                shared.fail(e.to_string());
                None
            }
        };
        let thread_shared = Arc::clone(&shared);
        let interval = config.flush_interval;
        let thread = std::thread::Builder::new()
            .name("otm-recorder".into())
            .spawn(move || run(writer, &rx, &thread_shared, interval))
            .ok();
        if thread.is_none() {
            shared.fail("cannot spawn the recorder thread".to_owned());
        }
        Self {
            tx,
            shared,
            dir: config.dir,
            queue_bytes: config.queue_bytes,
            topic_qos: config.topic_qos,
            topics: Mutex::new(Vec::new()),
            thread: Mutex::new(thread),
            summary: Mutex::new(None),
        }
    }

    /// Adds a topic of type `M` with the QoS it is offered with. Adding a name again returns
    /// the first handle (whatever its type: a second type for one topic is a bug of the caller,
    /// and its messages would be recorded under the first type's schema).
    pub fn add_topic<M: RosMessage>(&self, name: &str, qos: QosProfile) -> Topic<M> {
        let index = self
            .add_topic_named(name, M::ROS_NAME, qos)
            .map_or_else(|(index, _)| index, |id| id.0);
        Topic {
            index,
            _type: PhantomData,
        }
    }

    /// Adds a topic by type name `pkg/msg/Type`, which must be in [`crate::msgs::DEFINITIONS`].
    /// Adding a name again returns its id if the type is the same.
    pub fn add_topic_dyn(
        &self,
        name: &str,
        type_name: &str,
        qos: QosProfile,
    ) -> Result<TopicId, RecorderError> {
        self.add_topic_named(name, type_name, qos)
            .map_err(|(_, e)| e)
    }

    /// On error also the index of an existing topic of that name, if any.
    fn add_topic_named(
        &self,
        name: &str,
        type_name: &str,
        qos: QosProfile,
    ) -> Result<TopicId, (usize, RecorderError)> {
        let mut topics = self.topics.lock().unwrap_or_else(PoisonError::into_inner);
        if let Some(index) = topics.iter().position(|(n, _)| n == name) {
            return if topics[index].1 == type_name {
                Ok(TopicId(index))
            } else {
                Err((
                    index,
                    RecorderError::TopicType {
                        topic: name.to_owned(),
                        existing: topics[index].1.clone(),
                        requested: type_name.to_owned(),
                    },
                ))
            };
        }
        let (Some(schema), Some(hash)) = (
            crate::msgs::schema_text(type_name),
            crate::msgs::type_hash(type_name),
        ) else {
            return Err((
                usize::MAX,
                RecorderError::UnknownType {
                    topic: name.to_owned(),
                    type_name: type_name.to_owned(),
                },
            ));
        };
        topics.push((name.to_owned(), type_name.to_owned()));
        let index = topics.len() - 1;
        let spec = TopicSpec {
            name: name.to_owned(),
            type_name: type_name.to_owned(),
            schema_text: schema.to_owned(),
            type_hash: hash.to_owned(),
            qos,
        };
        // Blocking send: the thread must see the topic before its messages. A stopped thread
        // makes this fail, which is fine (nothing will be written anyway).
        let _ = self.tx.send(Command::AddTopic(spec));
        self.shared
            .topic_count
            .store(topics.len(), Ordering::SeqCst);
        Ok(TopicId(index))
    }

    /// Records serialised CDR (with the encapsulation header) by topic name, adding the topic
    /// on first use with the QoS from [`BagConfig::topic_qos`]: the shape of a tap on the
    /// node's publishers. Never blocks (but the first message of a new topic may wait for the
    /// queue); returns false if dropped, also for a type without a definition or a topic seen
    /// before with another type.
    pub fn record_named(&self, topic: &str, type_name: &str, cdr: &[u8], stamps: Stamps) -> bool {
        let qos = self.topic_qos.get(topic).copied().unwrap_or_default();
        match self.add_topic_named(topic, type_name, qos) {
            Ok(id) => self.record_cdr(id, cdr.to_vec(), stamps),
            Err(_) => {
                self.shared.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// Records `msg` on `topic`. Never blocks; returns false if the message was dropped (queue
    /// full, recorder failed or finished). Serialises on the caller's thread.
    pub fn record<M: RosMessage>(&self, topic: &Topic<M>, msg: &M, stamps: Stamps) -> bool {
        if self.shared.stopped.load(Ordering::Relaxed) {
            self.shared.dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        let mut data = Vec::with_capacity(msg.cdr_size_hint());
        if let Err(e) = msg.write_cdr(&mut data) {
            // Our own types always encode; a failure is a bug worth a visible error state.
            self.shared.fail(e.to_string());
            self.shared.dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        self.enqueue(topic.index, stamps, data)
    }

    /// Records already serialised CDR (with the encapsulation header) on `topic`.
    pub fn record_cdr(&self, topic: TopicId, cdr: Vec<u8>, stamps: Stamps) -> bool {
        if self.shared.stopped.load(Ordering::Relaxed) {
            self.shared.dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        self.enqueue(topic.0, stamps, cdr)
    }

    fn enqueue(&self, topic: usize, stamps: Stamps, data: Vec<u8>) -> bool {
        // A handle of a topic that could not be added (type without a definition).
        if topic >= self.shared.topic_count.load(Ordering::SeqCst) {
            self.shared.dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        let size = data.len() as u64;
        let queued = self.shared.queued_bytes.fetch_add(size, Ordering::SeqCst);
        // A message larger than the whole byte bound still goes through an empty queue.
        if queued > 0 && queued + size > self.queue_bytes {
            self.shared.queued_bytes.fetch_sub(size, Ordering::SeqCst);
            self.shared.dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        self.shared.queued.fetch_add(1, Ordering::SeqCst);
        match self.tx.try_send(Command::Message {
            topic,
            stamps,
            data,
        }) {
            Ok(()) => true,
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.shared.queued_bytes.fetch_sub(size, Ordering::SeqCst);
                self.shared.queued.fetch_sub(1, Ordering::SeqCst);
                self.shared.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// The recorder's state and counters.
    pub fn status(&self) -> RecorderStatus {
        let s = &self.shared;
        let failed = s
            .state
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone();
        let state = match failed {
            Some(reason) => RecorderState::Failed(reason),
            None if s.finished.load(Ordering::SeqCst) => RecorderState::Finished,
            None => RecorderState::Recording,
        };
        RecorderStatus {
            state,
            dir: self.dir.clone(),
            messages_written: s.written.load(Ordering::Relaxed),
            bytes_written: s.bytes.load(Ordering::Relaxed),
            dropped: s.dropped.load(Ordering::Relaxed),
            queued_messages: s.queued.load(Ordering::Relaxed),
            queued_bytes: s.queued_bytes.load(Ordering::Relaxed),
        }
    }

    /// The bag directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Writes what is queued, completes the MCAP (summary, footer) and writes `metadata.yaml`.
    /// Idempotent: later calls return the first result. Called by `Drop` too.
    pub fn finish(&self) -> Result<BagMetadata, RecorderError> {
        let mut summary = self.summary.lock().unwrap_or_else(PoisonError::into_inner);
        if summary.is_none() {
            let handle = self
                .thread
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .take();
            let (reply_tx, reply_rx) = mpsc::channel();
            let result = if self.tx.send(Command::Finish(reply_tx)).is_ok() {
                reply_rx
                    .recv()
                    .unwrap_or_else(|_| Err("recorder thread ended without an answer".to_owned()))
            } else {
                Err(self.failure_reason())
            };
            if let Some(h) = handle {
                let _ = h.join();
            }
            *summary = Some(result);
        }
        match summary.as_ref() {
            Some(Ok(m)) => Ok(m.clone()),
            Some(Err(reason)) => Err(RecorderError::Failed {
                reason: reason.clone(),
            }),
            None => unreachable!("set above"),
        }
    }

    fn failure_reason(&self) -> String {
        self.shared
            .state
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
            .unwrap_or_else(|| "recorder thread not running".to_owned())
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        let _ = self.finish();
    }
}

fn run(
    mut writer: Option<BagWriter>,
    rx: &mpsc::Receiver<Command>,
    shared: &Shared,
    interval: Duration,
) {
    let mut last_flush = Instant::now();
    let fail = |writer: &mut Option<BagWriter>, e: RecorderError| {
        let mut reason = e.to_string();
        if let Some(mut w) = writer.take()
            && let Err(e2) = w.abandon()
        {
            reason.push_str(&format!("; metadata.yaml not written either: {e2}"));
        }
        shared.fail(reason);
    };
    loop {
        let timeout = interval.saturating_sub(last_flush.elapsed());
        let command = match rx.recv_timeout(timeout) {
            Ok(c) => Some(c),
            Err(RecvTimeoutError::Timeout) => None,
            Err(RecvTimeoutError::Disconnected) => {
                // The Recorder was dropped without finish (cannot happen: Drop finishes).
                if let Some(w) = writer.as_mut() {
                    let _ = w.finish();
                }
                return;
            }
        };
        match command {
            Some(Command::Message {
                topic,
                stamps,
                data,
            }) => {
                shared
                    .queued_bytes
                    .fetch_sub(data.len() as u64, Ordering::SeqCst);
                shared.queued.fetch_sub(1, Ordering::SeqCst);
                match writer.as_mut() {
                    Some(w) => match w.write(topic, stamps.log_time, stamps.publish_time, data) {
                        Ok(()) => {
                            shared.written.fetch_add(1, Ordering::Relaxed);
                        }
                        Err(e) => {
                            shared.dropped.fetch_add(1, Ordering::Relaxed);
                            fail(&mut writer, e);
                        }
                    },
                    None => {
                        shared.dropped.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
            Some(Command::AddTopic(spec)) => {
                if let Some(w) = writer.as_mut()
                    && let Err(e) = w.add_topic(spec)
                {
                    fail(&mut writer, e);
                }
            }
            Some(Command::Finish(reply)) => {
                let result = match writer.as_mut() {
                    Some(w) => match w.finish() {
                        Ok(m) => {
                            shared.bytes.store(w.bytes_written(), Ordering::Relaxed);
                            shared.finished.store(true, Ordering::SeqCst);
                            shared.stopped.store(true, Ordering::SeqCst);
                            Ok(m)
                        }
                        Err(e) => {
                            let reason = e.to_string();
                            fail(&mut writer, e);
                            Err(reason)
                        }
                    },
                    None => Err(shared
                        .state
                        .lock()
                        .unwrap_or_else(PoisonError::into_inner)
                        .clone()
                        .unwrap_or_else(|| "recorder stopped".to_owned())),
                };
                let _ = reply.send(result);
                return;
            }
            None => {}
        }
        if last_flush.elapsed() >= interval {
            if let Some(w) = writer.as_mut()
                && let Err(e) = w.flush()
            {
                fail(&mut writer, e);
            }
            last_flush = Instant::now();
        }
        if let Some(w) = writer.as_ref() {
            shared.bytes.store(w.bytes_written(), Ordering::Relaxed);
        }
    }
}

// The node shares the recorder between its threads.
const _: () = {
    const fn send_sync<T: Send + Sync>() {}
    send_sync::<Recorder>();
};
