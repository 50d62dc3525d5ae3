//! Reading a bag back (for `otm_sim replay` and the tests): every message of every file of a bag
//! directory, in file order, streaming (memory bounded by the largest chunk), tolerating a file
//! that ends early (a recorder killed hard): the messages of its closed chunks come out, then
//! one error.

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use super::RecorderError;

/// One recorded message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagMessage {
    /// Full topic name.
    pub topic: String,
    /// `pkg/msg/Type` (the schema name).
    pub type_name: String,
    /// The channel's `offered_qos_profiles` metadata (YAML).
    pub offered_qos_profiles: String,
    /// MCAP `log_time` \[ns\].
    pub log_time: u64,
    /// MCAP `publish_time` \[ns\].
    pub publish_time: u64,
    /// CDR with the encapsulation header.
    pub data: Vec<u8>,
}

/// The MCAP files of a bag directory, `<name>_0.mcap`, `<name>_1.mcap`, ...
#[derive(Debug, Clone)]
pub struct BagReader {
    files: Vec<PathBuf>,
}

impl BagReader {
    /// Finds the files of the bag in `dir` (or a single `.mcap` file), ordered by split index.
    pub fn open(path: &Path) -> Result<Self, RecorderError> {
        if path.is_file() {
            return Ok(Self {
                files: vec![path.to_owned()],
            });
        }
        let read_err = |reason: String| RecorderError::Read {
            path: path.to_owned(),
            reason,
        };
        let entries = std::fs::read_dir(path).map_err(|e| read_err(e.to_string()))?;
        let mut files: Vec<(u64, PathBuf)> = Vec::new();
        for entry in entries {
            let p = entry.map_err(|e| read_err(e.to_string()))?.path();
            if p.extension().and_then(|e| e.to_str()) != Some("mcap") {
                continue;
            }
            let stem = p
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or_default()
                .to_owned();
            let index = stem
                .rsplit_once('_')
                .and_then(|(_, n)| n.parse().ok())
                .unwrap_or(0);
            files.push((index, p));
        }
        if files.is_empty() {
            return Err(read_err("no .mcap files".to_owned()));
        }
        files.sort();
        Ok(Self {
            files: files.into_iter().map(|(_, p)| p).collect(),
        })
    }

    /// The files, in order.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    /// Every message, file after file. A damaged or truncated file yields its readable messages
    /// and then one `Err` naming the file; reading goes on with the next file.
    pub fn messages(&self) -> impl Iterator<Item = Result<BagMessage, RecorderError>> + '_ {
        self.files.iter().flat_map(|path| {
            let opened = File::open(path).map_err(|e| RecorderError::Io {
                op: "open",
                path: path.clone(),
                source: e,
            });
            let reader: Box<dyn Iterator<Item = Result<BagMessage, RecorderError>>> = match opened {
                Err(e) => Box::new(std::iter::once(Err(e))),
                Ok(file) => {
                    let path = path.clone();
                    Box::new(
                        mcap::io::MessageReader::new(BufReader::new(file)).map(move |m| {
                            m.map(|m| BagMessage {
                                topic: m.channel.topic.clone(),
                                type_name: m
                                    .channel
                                    .schema
                                    .as_ref()
                                    .map(|s| s.name.clone())
                                    .unwrap_or_default(),
                                offered_qos_profiles: m
                                    .channel
                                    .metadata
                                    .get("offered_qos_profiles")
                                    .cloned()
                                    .unwrap_or_default(),
                                log_time: m.log_time,
                                publish_time: m.publish_time,
                                data: m.data.into_owned(),
                            })
                            .map_err(|e| RecorderError::Read {
                                path: path.clone(),
                                reason: e.to_string(),
                            })
                        }),
                    )
                }
            };
            reader
        })
    }
}
