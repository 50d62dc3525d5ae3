//! The node's recording: a [`crate::ros::node::Tap`] that hands every published message to the
//! [`crate::recorder::Recorder`] (its own writer thread; `record_named` never blocks the node):
//! the clouds, `/diagnostics`, `/clock`, `~/status`, `/parameter_events` and the node's `/rosout`
//! (`rcl_interfaces/msg/Log`), each under its name after remapping.
//! The bag goes to `<recording.directory>/<node>_<UTC time>/`, as `ros2 bag record` names bags;
//! a name already taken (a node restarted within the same second, two nodes started at once)
//! gets the first free suffix `_1`, `_2`, ... (the directory is made with `mkdir`, which only one
//! process can win). A bag that cannot be made stops the node before it starts; a recording that
//! fails later (a full disk) is reported at once and makes the node's exit status non-zero
//! ([`failure`]).

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use crate::recorder::{BagConfig, Preset, QosProfile, Recorder, RecorderState, Stamps};
use crate::ros::diagnostics::RecorderState as NodeRecorderState;
use crate::ros::tap::Tap;

/// A recorder behind the node's tap.
pub struct RecorderTap {
    recorder: Recorder,
}

impl RecorderTap {
    /// Starts a bag for node `node` (its full name, e.g. `/otm_sim`) under `directory`, with the
    /// QoS the node offers on each of its topics. `compression` is the `recording.compression`
    /// parameter (`none`, `lz4`, `zstd`). `topics` maps the node's topic names without
    /// remapping to those it publishes on (empty: no remapping).
    pub fn start(
        directory: &str,
        node: &str,
        compression: &str,
        topics: &[(String, String)],
        limits: crate::app::bag_output::BagLimits,
    ) -> anyhow::Result<Self> {
        let preset = match compression {
            "none" => Preset::None,
            "lz4" => Preset::Lz4,
            "zstd" => Preset::ZstdFast,
            other => anyhow::bail!(
                "recording.compression: unknown compression '{other}' (expected none | lz4 | zstd)"
            ),
        };
        let base = node.trim_start_matches('/').replace('/', "_");
        let now = chrono_like_utc();
        let dir = unique_bag_dir(Path::new(directory), &format!("{base}_{now}"))?;
        let mut config = limits.apply(BagConfig::new(&dir).preset(preset));
        // The node's offered QoS (src/ros/node.rs), so that replay and `ros2 bag play` offer
        // the same.
        let qos = [
            (format!("{node}/material_points"), QosProfile::reliable(2)),
            (format!("{node}/nodes"), QosProfile::reliable(2)),
            (format!("{node}/status"), QosProfile::reliable(10)),
            ("/diagnostics".to_owned(), QosProfile::reliable(10)),
            ("/clock".to_owned(), QosProfile::best_effort(1)),
            ("/parameter_events".to_owned(), QosProfile::reliable(1000)),
            // ros2-client's /rosout writer.
            (
                crate::ros::rosout::ROSOUT.to_owned(),
                QosProfile::reliable(1000).transient_local(),
            ),
        ];
        for (t, q) in qos {
            let name = topics
                .iter()
                .find(|(from, _)| *from == t)
                .map_or(t.clone(), |(_, to)| to.clone());
            config.topic_qos.insert(name, q);
        }
        let recorder = Recorder::start(config);
        if let RecorderState::Failed(reason) = recorder.status().state {
            anyhow::bail!("cannot record: {reason}");
        }
        Ok(Self { recorder })
    }

    /// Completes the MCAP and metadata.yaml.
    pub fn finish(&self) -> anyhow::Result<()> {
        self.recorder.finish()?;
        Ok(())
    }
}

impl Tap for RecorderTap {
    fn message(&mut self, topic: &str, ros_type: &str, cdr: &[u8], time_ns: i64) {
        let stamps = Stamps {
            log_time: Stamps::wall_now(),
            publish_time: time_ns.max(0) as u64,
        };
        self.recorder.record_named(topic, ros_type, cdr, stamps);
    }

    fn state(&self) -> NodeRecorderState {
        let s = self.recorder.status();
        match s.state {
            RecorderState::Recording => NodeRecorderState::Recording {
                path: s.dir.display().to_string(),
                messages: s.messages_written,
                bytes: s.bytes_written,
                dropped: s.dropped,
            },
            RecorderState::Failed(reason) => NodeRecorderState::Failed(reason),
            RecorderState::Finished => NodeRecorderState::Disabled,
        }
    }
}

impl Drop for RecorderTap {
    fn drop(&mut self) {
        // Finish on every way out (SIGINT/SIGTERM end the node loop, then the tap is dropped).
        if let Err(e) = self.recorder.finish() {
            let reason = e.to_string();
            eprintln!("otm_sim: recorder: {reason}");
            *FAILURE
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner) = Some(reason);
        }
    }
}

/// The reason the node's recording failed, set when its tap is dropped.
static FAILURE: Mutex<Option<String>> = Mutex::new(None);

/// Why the node's recording failed (a full disk, an I/O error), once the node has ended; `None`
/// if it did not fail (or did not record).
pub fn failure() -> Option<String> {
    FAILURE
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
        .clone()
}

/// Makes `<parent>/<name>` or, if that exists, the first free `<parent>/<name>_<k>` (k = 1, 2,
/// ...) with `mkdir` (atomic: two processes never get the same one), and returns it, empty.
pub fn unique_bag_dir(parent: &Path, name: &str) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(parent).map_err(|e| {
        anyhow::anyhow!("cannot create the bag directory {}: {e}", parent.display())
    })?;
    for k in 0..10_000u32 {
        let dir = if k == 0 {
            parent.join(name)
        } else {
            parent.join(format!("{name}_{k}"))
        };
        match std::fs::create_dir(&dir) {
            Ok(()) => return Ok(dir),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => anyhow::bail!("cannot create the bag directory {}: {e}", dir.display()),
        }
    }
    anyhow::bail!(
        "cannot create the bag directory {}: {name} and its suffixes _1 to _9999 are all taken",
        parent.display()
    )
}

/// `YYYY_MM_DD-HH_MM_SS` in UTC from the system clock (rosbag2's default bag name format).
fn chrono_like_utc() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let (days, rem) = (secs / 86_400, secs % 86_400);
    let (h, m, s) = (rem / 3600, rem % 3600 / 60, rem % 60);
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let mo = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(mo <= 2);
    format!("{y:04}_{mo:02}_{d:02}-{h:02}_{m:02}_{s:02}")
}

/// The recorder of a node about to start, from its `recording.*` parameters.
pub fn tap_for(setup: &crate::ros::node::NodeSetup) -> anyhow::Result<Option<Box<dyn Tap>>> {
    let p = &setup.params;
    if !p.boolean("recording.enabled") {
        return Ok(None);
    }
    let fqn = if setup.namespace == "/" {
        format!("/{}", setup.name)
    } else {
        format!("{}/{}", setup.namespace.trim_end_matches('/'), setup.name)
    };
    let topics = crate::ros::remap::topic_table(&setup.remaps, &setup.namespace, &setup.name)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let limits = crate::app::bag_output::BagLimits {
        max_bag_size: p.integer("recording.max_bag_size").max(0) as u64,
        max_bag_duration: p.integer("recording.max_bag_duration").max(0) as u64,
    };
    let tap = RecorderTap::start(
        p.string("recording.directory"),
        &fqn,
        p.string("recording.compression"),
        &topics,
        limits,
    )?;
    Ok(Some(Box::new(tap)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A restart within the same second, or two nodes at once: each gets its own directory.
    #[test]
    fn a_taken_bag_name_gets_the_next_suffix() {
        let parent = std::env::temp_dir().join(format!("otm_unique_bag_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&parent);
        let dirs: Vec<PathBuf> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..4)
                .map(|_| s.spawn(|| unique_bag_dir(&parent, "otm_sim_2026_01_01-00_00_00")))
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().unwrap().unwrap())
                .collect()
        });
        let mut names: Vec<String> = dirs
            .iter()
            .map(|d| d.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(
            names,
            [
                "otm_sim_2026_01_01-00_00_00",
                "otm_sim_2026_01_01-00_00_00_1",
                "otm_sim_2026_01_01-00_00_00_2",
                "otm_sim_2026_01_01-00_00_00_3",
            ]
        );
        // A parent that cannot be made: an error naming it, never a run without a bag.
        let blocker = parent.join("file");
        std::fs::write(&blocker, b"x").unwrap();
        let e = unique_bag_dir(&blocker.join("sub"), "b")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("cannot create the bag directory") && e.contains("file/sub"),
            "{e}"
        );
        std::fs::remove_dir_all(&parent).unwrap();
    }
}
