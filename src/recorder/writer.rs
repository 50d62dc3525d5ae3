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
}

/// Cuts `file` to `len` bytes (the end of its last closed chunk) and ends it as a valid MCAP
/// without summary: a DataEnd record (data section CRC 0: not computed), a Footer (summary start
/// 0, summary offset start 0, CRC 0: no summary) and the closing magic (MCAP spec, "Records").
fn end_truncated(mut file: File, len: u64) -> io::Result<()> {
    file.set_len(len)?;
    file.seek(SeekFrom::Start(len))?;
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
    file.write_all(&tail)?;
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
        };
        for topic in &self.topics {
            Self::add_channel(&mut open, topic)?;
        }
        // The header, schemas and channels on disk: what a failure truncates back to at least.
        open.mcap.flush().map_err(|e| mcap_err(&open.path, e))?;
        open.durable_bytes = open.len.load(Ordering::Relaxed);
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
        let metadata = BTreeMap::from([
            (
                "offered_qos_profiles".to_owned(),
                qos_yaml_string(&[topic.qos]),
            ),
            ("topic_type_hash".to_owned(), topic.type_hash.clone()),
        ]);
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
    /// reached the maximum size (as rosbag2 does, before the write).
    pub fn write(
        &mut self,
        topic: usize,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<(), RecorderError> {
        // The file's size counts the open chunk at its uncompressed size, so that a file ends
        // near the limit even when its chunks are large.
        if let (Some(max), Some(open)) = (self.settings.max_file_size, self.current.as_ref())
            && open.len.load(Ordering::Relaxed) + open.pending_bytes >= max
            && open.pending_total.count + open.durable.count > 0
        {
            self.split()?;
        }
        let open = self.current.as_mut().ok_or(RecorderError::Finished)?;
        self.sequences[topic] = self.sequences[topic].wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: open.channels[topic],
            sequence: self.sequences[topic],
            log_time,
            publish_time,
        };
        open.mcap
            .write_to_known_channel(&header, data)
            .map_err(|e| mcap_err(&open.path, e))?;
        // Counted as durable at the next flush (a chunk that closes on size alone may still sit
        // in the file buffer until then).
        open.pending[topic].add(log_time);
        open.pending_total.add(log_time);
        open.pending_bytes += data.len() as u64;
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
        let Some(mut open) = self.current.take() else {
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
        let path = self.dir.join("metadata.yaml");
        let tmp = self.dir.join(".metadata.yaml.tmp");
        fs::write(&tmp, self.metadata().to_yaml()).map_err(|e| {
            let _ = fs::remove_file(&tmp);
            io_err("write", &tmp, e)
        })?;
        fs::rename(&tmp, &path).map_err(|e| io_err("rename", &path, e))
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

    /// After a failure: drop the broken file without touching it again (its closed chunks stay
    /// readable) and try to leave a `metadata.yaml` for what is durable.
    pub fn abandon(&mut self) -> Result<(), RecorderError> {
        if let Some(open) = self.current.take() {
            self.files.push(FileInfo {
                path: self.file_name(self.files.len()),
                starting_time: open.durable.start,
                duration: open.durable.end - open.durable.start,
                message_count: open.durable.count,
            });
            // Dropping the mcap writer would try to write a summary; take the file out
            // without finishing, drop what is buffered, cut the file back to its last closed
            // chunk (a full disk gets that space back) and end it with a DataEnd and a footer
            // without summary: MCAP readers then read it whole (non-indexed), where the torn
            // chunk made it unreadable.
            let file = open.mcap.into_inner();
            let (file, _unwritten) = file.inner.into_parts();
            let ended = end_truncated(file, open.durable_bytes)
                .map_err(|e| io_err("truncate", &open.path, e));
            self.finished = true;
            let meta = self.write_metadata_yaml();
            return ended.and(meta);
        }
        self.finished = true;
        self.write_metadata_yaml()
    }
}
