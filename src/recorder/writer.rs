//! The synchronous bag writer: files, splitting, MCAP records, metadata. The [`super::Recorder`]
//! runs one of these on its own thread.

use std::collections::BTreeMap;
use std::fs::{self, File};
use std::io::{self, BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use super::metadata::{BagMetadata, FileInfo, TopicInfo};
use super::qos::{QosProfile, qos_yaml_string};
use super::{RecorderError, StorageSettings};

/// A topic as the writer knows it.
#[derive(Debug, Clone)]
pub(crate) struct TopicSpec {
    pub name: String,
    pub type_name: String,
    pub schema_text: String,
    pub type_hash: String,
    pub qos: QosProfile,
}

/// A file that counts the bytes that reached it (the high-water mark of the position).
struct CountingFile {
    inner: BufWriter<File>,
    pos: u64,
    len: Arc<AtomicU64>,
}

impl Write for CountingFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.pos += n as u64;
        self.len.fetch_max(self.pos, Ordering::Relaxed);
        Ok(n)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

impl Seek for CountingFile {
    fn seek(&mut self, to: SeekFrom) -> io::Result<u64> {
        self.pos = self.inner.seek(to)?;
        Ok(self.pos)
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct Span {
    start: u64,
    end: u64,
    count: u64,
}

impl Span {
    fn add(&mut self, t: u64) {
        if self.count == 0 {
            self.start = t;
            self.end = t;
        } else {
            self.start = self.start.min(t);
            self.end = self.end.max(t);
        }
        self.count += 1;
    }
    fn merge(&mut self, o: &Span) {
        if o.count == 0 {
            return;
        }
        if self.count == 0 {
            *self = *o;
        } else {
            self.start = self.start.min(o.start);
            self.end = self.end.max(o.end);
            self.count += o.count;
        }
    }
}

/// A message handed to the writer since the file's last flush, kept until it reaches the file:
/// after a failure, [`BagWriter::abandon`] writes what of these still fits (MCAP Message records
/// outside chunks) after the last closed chunk. Bounded by [`hold_limit`].
struct Held {
    topic: usize,
    sequence: u32,
    log_time: u64,
    publish_time: u64,
    data: Vec<u8>,
}

/// Message bytes held before a flush is forced \[bytes\]: twice the chunk size, at least 8 MiB
/// (the recorder's memory beyond its queue is at most this plus one message).
fn hold_limit(chunk_size: u64) -> u64 {
    (2 * chunk_size).max(8 << 20)
}

struct OpenFile {
    mcap: mcap::Writer<CountingFile>,
    path: PathBuf,
    /// Bytes that reached the file.
    len: Arc<AtomicU64>,
    /// Channel id per topic index.
    channels: Vec<u16>,
    /// Schema id per type name.
    schemas: BTreeMap<String, u16>,
    /// Messages written into the current (open) chunk, per topic.
    pending: Vec<Span>,
    pending_total: Span,
    /// Uncompressed bytes of the messages since the last flush (an upper bound of what the open
    /// chunk will add to the file, before compression).
    pending_bytes: u64,
    /// Messages in closed chunks of this file.
    durable: Span,
    /// File length \[bytes\] at the end of the last closed chunk that reached the file.
    durable_bytes: u64,
    /// Channels (the first this many topics) whose Channel record is within `durable_bytes`.
    durable_channels: usize,
    /// The messages since the last flush, in order (also the one whose write failed).
    held: Vec<Held>,
    /// Their data bytes.
    held_bytes: u64,
}

/// The DataEnd record (data section CRC 0: not computed), a Footer (summary start 0, summary
/// offset start 0, CRC 0: no summary) and the closing magic (MCAP spec, "Records").
fn mcap_tail() -> Vec<u8> {
    let mut tail = Vec::with_capacity(13 + 29 + 8);
    tail.push(0x0F); // DataEnd
    tail.extend_from_slice(&4u64.to_le_bytes());
    tail.extend_from_slice(&0u32.to_le_bytes());
    tail.push(0x02); // Footer
    tail.extend_from_slice(&20u64.to_le_bytes());
    tail.extend_from_slice(&0u64.to_le_bytes());
    tail.extend_from_slice(&0u64.to_le_bytes());
    tail.extend_from_slice(&0u32.to_le_bytes());
    tail.extend_from_slice(b"\x89MCAP0\r\n");
    tail
}

/// MCAP string / bytes: u32 length, then the bytes.
fn put_sized(out: &mut Vec<u8>, b: &[u8]) {
    out.extend_from_slice(&(b.len() as u32).to_le_bytes());
    out.extend_from_slice(b);
}

/// One MCAP record: opcode, u64 content length, content.
fn put_record(out: &mut Vec<u8>, op: u8, content: &[u8]) {
    out.push(op);
    out.extend_from_slice(&(content.len() as u64).to_le_bytes());
    out.extend_from_slice(content);
}

/// The Schema (0x03) and Channel (0x04) records of `topic` (MCAP spec, "Records"): the same
/// content the mcap writer gave them, so a reader meeting them twice sees identical records.
fn schema_and_channel(out: &mut Vec<u8>, topic: &TopicSpec, schema: u16, channel: u16) {
    let mut c = Vec::new();
    c.extend_from_slice(&schema.to_le_bytes());
    put_sized(&mut c, topic.type_name.as_bytes());
    put_sized(&mut c, b"ros2msg");
    put_sized(&mut c, topic.schema_text.as_bytes());
    put_record(out, 0x03, &c);
    let mut m = Vec::new();
    for (k, v) in channel_metadata(topic) {
        put_sized(&mut m, k.as_bytes());
        put_sized(&mut m, v.as_bytes());
    }
    let mut c = Vec::new();
    c.extend_from_slice(&channel.to_le_bytes());
    c.extend_from_slice(&schema.to_le_bytes());
    put_sized(&mut c, topic.name.as_bytes());
    put_sized(&mut c, b"cdr");
    put_sized(&mut c, &m);
    put_record(out, 0x04, &c);
}

/// A Message (0x05) record outside any chunk.
fn message_record(out: &mut Vec<u8>, channel: u16, h: &Held) {
    out.push(0x05);
    out.extend_from_slice(&(22 + h.data.len() as u64).to_le_bytes());
    out.extend_from_slice(&channel.to_le_bytes());
    out.extend_from_slice(&h.sequence.to_le_bytes());
    out.extend_from_slice(&h.log_time.to_le_bytes());
    out.extend_from_slice(&h.publish_time.to_le_bytes());
    out.extend_from_slice(&h.data);
}

/// The metadata of a topic's channel (rosbag2's keys).
fn channel_metadata(topic: &TopicSpec) -> BTreeMap<String, String> {
    BTreeMap::from([
        (
            "offered_qos_profiles".to_owned(),
            qos_yaml_string(&[topic.qos]),
        ),
        ("topic_type_hash".to_owned(), topic.type_hash.clone()),
    ])
}

/// Ends `file` at `len` with [`mcap_tail`]: a valid MCAP without summary.
fn end_at(file: &mut File, len: u64) -> io::Result<()> {
    file.set_len(len)?;
    file.seek(SeekFrom::Start(len))?;
    file.write_all(&mcap_tail())?;
    file.sync_all()
}

/// Writes one bag directory.
pub(crate) struct BagWriter {
    dir: PathBuf,
    name: String,
    settings: StorageSettings,
    custom_data: BTreeMap<String, String>,
    topics: Vec<TopicSpec>,
    /// Durable (in closed chunks) message counts per topic.
    topic_counts: Vec<u64>,
    sequences: Vec<u32>,
    /// Closed files.
    files: Vec<FileInfo>,
    bag_span: Span,
    current: Option<OpenFile>,
    /// Bytes in finished files.
    closed_bytes: u64,
    finished: bool,
}

fn io_err(op: &'static str, path: &Path, source: io::Error) -> RecorderError {
    RecorderError::Io {
        op,
        path: path.to_owned(),
        source,
    }
}

fn mcap_err(path: &Path, source: mcap::McapError) -> RecorderError {
    match source {
        mcap::McapError::Io(e) => io_err("write", path, e),
        other => RecorderError::Mcap {
            path: path.to_owned(),
            message: other.to_string(),
        },
    }
}

impl BagWriter {
    /// Creates the bag directory (which must not exist or be empty) and opens `<name>_0.mcap`.
    pub fn create(
        dir: &Path,
        settings: StorageSettings,
        custom_data: BTreeMap<String, String>,
    ) -> Result<Self, RecorderError> {
        let name = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .filter(|n| !n.is_empty() && n != "..")
            .ok_or_else(|| RecorderError::BadPath {
                path: dir.to_owned(),
                reason: "the bag directory needs a final path component to name its files",
            })?;
        // A parent that exists (even as a file: then create_dir says ENOTDIR for the bag itself)
        // is left alone.
        if let Some(parent) = dir
            .parent()
            .filter(|p| !p.as_os_str().is_empty() && !p.exists())
        {
            fs::create_dir_all(parent).map_err(|e| io_err("create directory", parent, e))?;
        }
        match fs::create_dir(dir) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists && dir.is_dir() => {
                let mut entries = fs::read_dir(dir).map_err(|e| io_err("read", dir, e))?;
                if entries.next().is_some() {
                    return Err(RecorderError::Exists {
                        path: dir.to_owned(),
                    });
                }
            }
            Err(e) => return Err(io_err("create directory", dir, e)),
        }
        let mut writer = Self {
            dir: dir.to_owned(),
            name,
            settings,
            custom_data,
            topics: Vec::new(),
            topic_counts: Vec::new(),
            sequences: Vec::new(),
            files: Vec::new(),
            bag_span: Span::default(),
            current: None,
            closed_bytes: 0,
            finished: false,
        };
        writer.open_next()?;
        Ok(writer)
    }

    fn file_name(&self, index: usize) -> String {
        format!("{}_{index}.mcap", self.name)
    }

    fn open_next(&mut self) -> Result<(), RecorderError> {
        let path = self.dir.join(self.file_name(self.files.len()));
        let file = File::create_new(&path).map_err(|e| io_err("create", &path, e))?;
        // A file that could not even take its header is not left behind (metadata.yaml would
        // not list it).
        self.start_file(path.clone(), file).inspect_err(|_| {
            let _ = fs::remove_file(&path);
        })
    }

    fn start_file(&mut self, path: PathBuf, file: File) -> Result<(), RecorderError> {
        let len = Arc::new(AtomicU64::new(0));
        let counting = CountingFile {
            inner: BufWriter::with_capacity(1 << 20, file),
            pos: 0,
            len: Arc::clone(&len),
        };
        let s = &self.settings;
        let mut opts = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("otm_sim ", env!("CARGO_PKG_VERSION")))
            .compression(s.compression.to_mcap())
            .chunk_size(Some(s.chunk_size))
            .calculate_chunk_crcs(s.chunk_crc)
            .calculate_data_section_crc(s.chunk_crc)
            .compression_level(s.compression_level);
        // One compression thread: the recorder must not take the solver's cores.
        opts = opts.compression_threads(0);
        let mcap = opts.create(counting).map_err(|e| mcap_err(&path, e))?;
        let mut open = OpenFile {
            mcap,
            path,
            len,
            channels: Vec::new(),
            schemas: BTreeMap::new(),
            pending: Vec::new(),
            pending_total: Span::default(),
            pending_bytes: 0,
            durable: Span::default(),
            durable_bytes: 0,
            durable_channels: 0,
            held: Vec::new(),
            held_bytes: 0,
        };
        for topic in &self.topics {
            Self::add_channel(&mut open, topic)?;
        }
        // The header, schemas and channels on disk: what a failure truncates back to at least.
        open.mcap.flush().map_err(|e| mcap_err(&open.path, e))?;
        open.durable_bytes = open.len.load(Ordering::Relaxed);
        open.durable_channels = open.channels.len();
        self.current = Some(open);
        Ok(())
    }

    fn add_channel(open: &mut OpenFile, topic: &TopicSpec) -> Result<(), RecorderError> {
        let schema = match open.schemas.get(&topic.type_name) {
            Some(&id) => id,
            None => {
                let id = open
                    .mcap
                    .add_schema(&topic.type_name, "ros2msg", topic.schema_text.as_bytes())
                    .map_err(|e| mcap_err(&open.path, e))?;
                open.schemas.insert(topic.type_name.clone(), id);
                id
            }
        };
        let metadata = channel_metadata(topic);
        let channel = open
            .mcap
            .add_channel(schema, &topic.name, "cdr", &metadata)
            .map_err(|e| mcap_err(&open.path, e))?;
        open.channels.push(channel);
        open.pending.push(Span::default());
        Ok(())
    }

    /// Adds a topic; returns its index. A topic name may be added once.
    pub fn add_topic(&mut self, topic: TopicSpec) -> Result<usize, RecorderError> {
        if let Some(i) = self.topics.iter().position(|t| t.name == topic.name) {
            if self.topics[i].type_name != topic.type_name {
                return Err(RecorderError::TopicType {
                    topic: topic.name,
                    existing: self.topics[i].type_name.clone(),
                    requested: topic.type_name,
                });
            }
            return Ok(i);
        }
        if let Some(open) = self.current.as_mut() {
            Self::add_channel(open, &topic)?;
        }
        self.topics.push(topic);
        self.topic_counts.push(0);
        self.sequences.push(0);
        Ok(self.topics.len() - 1)
    }

    /// Bytes that reached the disk so far, over all files.
    pub fn bytes_written(&self) -> u64 {
        self.closed_bytes
            + self
                .current
                .as_ref()
                .map_or(0, |f| f.len.load(Ordering::Relaxed))
    }

    /// Writes one message (CDR with encapsulation header). Splits first if the current file has
    /// reached the maximum size (as rosbag2 does, before the write). The message is held until
    /// it reaches the file (flushes are forced every [`hold_limit`] bytes).
    pub fn write(
        &mut self,
        topic: usize,
        log_time: u64,
        publish_time: u64,
        data: Vec<u8>,
    ) -> Result<(), RecorderError> {
        // The file's size counts the open chunk at its uncompressed size, so that a file ends
        // near the limit even when its chunks are large.
        let full = |open: &OpenFile| {
            self.settings
                .max_file_size
                .is_some_and(|max| open.len.load(Ordering::Relaxed) + open.pending_bytes >= max)
        };
        // The span of log time in the file, this message included (the earliest message of
        // the file may be in the open chunk or in a closed one).
        let long = |open: &OpenFile| {
            let first = match (open.durable.count, open.pending_total.count) {
                (0, 0) => return false,
                (0, _) => open.pending_total.start,
                (_, 0) => open.durable.start,
                _ => open.durable.start.min(open.pending_total.start),
            };
            self.settings
                .max_file_duration
                .is_some_and(|max| log_time.saturating_sub(first) >= max)
        };
        if let Some(open) = self.current.as_ref()
            && open.pending_total.count + open.durable.count > 0
            && (full(open) || long(open))
            && let Err(e) = self.split()
        {
            // The full file is still open when closing it failed: hold the message there, for
            // `abandon` (a failure in opening the next file leaves nothing to add it to).
            if let Some(open) = self.current.as_mut() {
                open.held_bytes += data.len() as u64;
                open.held.push(Held {
                    sequence: self.sequences[topic].wrapping_add(1),
                    topic,
                    log_time,
                    publish_time,
                    data,
                });
            }
            return Err(e);
        }
        let open = self.current.as_mut().ok_or(RecorderError::Finished)?;
        self.sequences[topic] = self.sequences[topic].wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: open.channels[topic],
            sequence: self.sequences[topic],
            log_time,
            publish_time,
        };
        let written = open.mcap.write_to_known_channel(&header, &data);
        open.held_bytes += data.len() as u64;
        open.held.push(Held {
            topic,
            sequence: header.sequence,
            log_time,
            publish_time,
            data,
        });
        written.map_err(|e| mcap_err(&open.path, e))?;
        // Counted as durable at the next flush (a chunk that closes on size alone may still sit
        // in the file buffer until then).
        open.pending[topic].add(log_time);
        open.pending_total.add(log_time);
        open.pending_bytes += open.held.last().map_or(0, |h| h.data.len() as u64);
        if open.held_bytes >= hold_limit(self.settings.chunk_size) {
            self.flush()?;
        }
        Ok(())
    }

    /// Closes the open chunk and flushes it to the file, so that a crash after this loses
    /// nothing written before.
    pub fn flush(&mut self) -> Result<(), RecorderError> {
        let Some(open) = self.current.as_mut() else {
            return Ok(());
        };
        if open.pending_total.count == 0 {
            return Ok(());
        }
        open.mcap.flush().map_err(|e| mcap_err(&open.path, e))?;
        open.durable_bytes = open.len.load(Ordering::Relaxed);
        open.durable_channels = open.channels.len();
        open.held.clear();
        open.held_bytes = 0;
        for (i, span) in open.pending.iter_mut().enumerate() {
            self.topic_counts[i] += span.count;
            *span = Span::default();
        }
        open.durable.merge(&open.pending_total);
        self.bag_span.merge(&open.pending_total);
        open.pending_total = Span::default();
        open.pending_bytes = 0;
        Ok(())
    }

    /// Metadata of what is durable now, with `current` listed as a file if open.
    pub fn metadata(&self) -> BagMetadata {
        let mut files = self.files.clone();
        if let Some(open) = &self.current {
            files.push(FileInfo {
                path: self.file_name(self.files.len()),
                starting_time: open.durable.start,
                duration: open.durable.end - open.durable.start,
                message_count: open.durable.count,
            });
        }
        BagMetadata {
            starting_time: self.bag_span.start,
            duration: self.bag_span.end - self.bag_span.start,
            message_count: self.bag_span.count,
            topics: self
                .topics
                .iter()
                .zip(&self.topic_counts)
                .map(|(t, &count)| TopicInfo {
                    name: t.name.clone(),
                    type_name: t.type_name.clone(),
                    qos: vec![t.qos],
                    type_hash: t.type_hash.clone(),
                    message_count: count,
                })
                .collect(),
            files,
            custom_data: self.custom_data.clone(),
            ros_distro: "jazzy".to_owned(),
        }
    }

    /// Finishes the current file: pending chunk, `rosbag2` metadata record, summary, footer.
    fn close_current(&mut self) -> Result<(), RecorderError> {
        self.flush()?;
        let metadata = self.metadata();
        // Taken out only once its summary is written: after a failure here, `abandon` still
        // has the file to cut back and end.
        let Some(open) = self.current.as_mut() else {
            return Ok(());
        };
        let record = mcap::records::Metadata {
            name: "rosbag2".to_owned(),
            metadata: BTreeMap::from([("serialized_metadata".to_owned(), metadata.body_yaml(""))]),
        };
        open.mcap
            .write_metadata(&record)
            .map_err(|e| mcap_err(&open.path, e))?;
        open.mcap.finish().map_err(|e| mcap_err(&open.path, e))?;
        let Some(open) = self.current.take() else {
            return Ok(());
        };
        let mut file = open.mcap.into_inner();
        file.flush().map_err(|e| io_err("write", &open.path, e))?;
        let inner = file
            .inner
            .into_inner()
            .map_err(|e| io_err("write", &open.path, e.into_error()))?;
        inner
            .sync_all()
            .map_err(|e| io_err("sync", &open.path, e))?;
        self.closed_bytes += open.len.load(Ordering::Relaxed);
        self.files.push(FileInfo {
            path: self.file_name(self.files.len()),
            starting_time: open.durable.start,
            duration: open.durable.end - open.durable.start,
            message_count: open.durable.count,
        });
        Ok(())
    }

    fn split(&mut self) -> Result<(), RecorderError> {
        self.close_current()?;
        self.open_next()
    }

    /// Writes `metadata.yaml` for what is durable now (a failed write leaves no temporary file).
    pub fn write_metadata_yaml(&self) -> Result<(), RecorderError> {
        self.write_yaml(&self.metadata())
    }

    fn write_yaml(&self, meta: &BagMetadata) -> Result<(), RecorderError> {
        let path = self.dir.join("metadata.yaml");
        let tmp = self.dir.join(".metadata.yaml.tmp");
        fs::write(&tmp, meta.to_yaml()).map_err(|e| {
            let _ = fs::remove_file(&tmp);
            io_err("write", &tmp, e)
        })?;
        fs::rename(&tmp, &path).map_err(|e| {
            let _ = fs::remove_file(&tmp);
            io_err("rename", &path, e)
        })
    }

    /// Completes the bag: the last file's summary and footer, then `metadata.yaml`.
    pub fn finish(&mut self) -> Result<BagMetadata, RecorderError> {
        if !self.finished {
            self.close_current()?;
            self.write_metadata_yaml()?;
            self.finished = true;
        }
        Ok(self.metadata())
    }

    /// After a failure: end the broken file as a readable MCAP holding every message that fits,
    /// and leave a `metadata.yaml` that counts exactly those.
    ///
    /// The file is cut back to its last closed chunk (`durable_bytes`: a full disk gets the torn
    /// chunk's space back), then the held messages (everything handed to [`Self::write`] since,
    /// including the one whose write failed) are appended one by one as Message records outside
    /// chunks, after the Schema and Channel records of topics added since, until a write fails;
    /// then a DataEnd and a footer without summary (MCAP readers read such a file whole,
    /// non-indexed). Where the tail or `metadata.yaml` does not fit, held messages are dropped
    /// from the end (one for the tail, 4 KiB of them per `metadata.yaml` retry) until both do.
    /// What is lost is thus only what the disk cannot hold, less the room of the tail and
    /// `metadata.yaml` (at most 4 KiB more than they need).
    pub fn abandon(&mut self) -> Result<(), RecorderError> {
        /// What each retry of `metadata.yaml` gives back at least \[bytes\]: a page.
        const YAML_ROOM: u64 = 4 << 10;
        self.finished = true;
        let Some(open) = self.current.take() else {
            return self.write_metadata_yaml();
        };
        // Dropping the mcap writer would try to write a summary; take the file out without
        // finishing and drop what is buffered.
        let counting = open.mcap.into_inner();
        let (mut file, _unwritten) = counting.inner.into_parts();
        let base = open.durable_bytes;
        let mut ends = Vec::with_capacity(open.held.len());
        let appended = (|| -> io::Result<()> {
            file.set_len(base)?;
            file.seek(SeekFrom::Start(base))?;
            let mut buf = Vec::new();
            for (i, t) in self.topics.iter().enumerate().skip(open.durable_channels) {
                if let (Some(&schema), Some(&channel)) =
                    (open.schemas.get(&t.type_name), open.channels.get(i))
                {
                    schema_and_channel(&mut buf, t, schema, channel);
                }
            }
            file.write_all(&buf)?;
            let mut pos = base + buf.len() as u64;
            for h in &open.held {
                buf.clear();
                message_record(&mut buf, open.channels[h.topic], h);
                file.write_all(&buf)?;
                pos += buf.len() as u64;
                ends.push(pos);
            }
            Ok(())
        })();
        // Write errors here are the expected end of what fits (a full disk).
        let _ = appended;
        let end_of = |k: usize| if k == 0 { base } else { ends[k - 1] };
        let mut kept = ends.len();
        let ended = loop {
            match end_at(&mut file, end_of(kept)) {
                Ok(()) => break Ok(()),
                Err(_) if kept > 0 => kept -= 1,
                Err(e) => break Err(io_err("truncate", &open.path, e)),
            }
        };
        let durable = (
            self.topic_counts.clone(),
            self.bag_span,
            open.durable,
            self.files.len(),
        );
        let mut meta_result;
        loop {
            // The counts as of `kept` rescued messages.
            (self.topic_counts, self.bag_span) = (durable.0.clone(), durable.1);
            let mut file_span = durable.2;
            self.files.truncate(durable.3);
            for h in &open.held[..kept] {
                self.topic_counts[h.topic] += 1;
                self.bag_span.add(h.log_time);
                file_span.add(h.log_time);
            }
            self.files.push(FileInfo {
                path: self.file_name(self.files.len()),
                starting_time: file_span.start,
                duration: file_span.end - file_span.start,
                message_count: file_span.count,
            });
            meta_result = self.write_metadata_yaml();
            if meta_result.is_ok() || kept == 0 || ended.is_err() {
                break;
            }
            // Room for metadata.yaml: give back rescued messages from the end, at least
            // `YAML_ROOM` bytes of them.
            let target = end_of(kept).saturating_sub(YAML_ROOM);
            while kept > 0 && end_of(kept) > target {
                kept -= 1;
            }
            if end_at(&mut file, end_of(kept)).is_err() {
                kept = 0;
                let _ = end_at(&mut file, base);
            }
        }
        ended.and(meta_result)
    }
}
