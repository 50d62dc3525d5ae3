//! Delivery of `~/material_points`: a reliable RustDDS writer with latest-only flow control and
//! acknowledgement tracking, so that the node can say on `/diagnostics` when its clouds do not
//! arrive rather than publish into the void.
//!
//! Why: RustDDS 0.15.1 sends every fragment of a sample at once (on loopback as 64 KiB
//! datagrams of 255 fragments of 256 bytes; on a 1500-byte MTU as 1452-byte datagrams), and
//! repairs lost fragments slowly (8 fragments of 256 bytes per NACK_FRAG round, one round per
//! repair interval: 10 ms, or a fifth of the writer's Deadline clamped to 1..100 ms). A
//! subscriber whose socket receive buffer is smaller than a cloud loses fragments in every
//! burst; if the writer then pushes the next cloud while the last one is still being repaired,
//! the reader never completes any (docs/ros_performance.md has the measurements).
//!
//! What [`CloudWriter`] does:
//! - **At most [`MAX_IN_FLIGHT`] clouds in flight.** A cloud is written only while fewer than
//!   that are unacknowledged by some matched reliable reader and younger than their
//!   acknowledgement bound ([`ack_bound`]); a cloud that arrives meanwhile replaces the waiting
//!   one (newest wins, counted as skipped). A slow reliable subscriber thus gets fewer, complete
//!   clouds, and the writer's repair traffic is not buried under new bursts.
//! - **Fast repair.** The writer offers a Deadline of [`OFFERED_DEADLINE`]: RustDDS derives its
//!   repair interval from it (1 ms instead of 10 ms), and a reader requesting no deadline (every
//!   ROS 2 default) or a longer one matches. RustDDS enforces no deadline on the writer side.
//! - **Bounded memory.** ResourceLimits `max_samples` [`MAX_UNACKED`]: RustDDS retains
//!   unacknowledged samples for repair, up to this many; a reader that never acknowledges
//!   (a killed process until its lease expires) costs at most that many clouds of memory.
//! - **Never blocks.** The reliable `max_blocking_time` is zero and every acknowledgement check
//!   is a zero-timeout poll: a full send window fails the write at once (counted).
//! - **Never wedged.** RustDDS's send window is `max_samples`: once that many clouds are
//!   unacknowledged by some reader, every write fails until that reader acknowledges them or
//!   leaves, and a reader with a small receive buffer may never complete them (measured: 143 of
//!   143 writes failed for 30 s to a 64 kB-buffer reader of 7.2 MB clouds, even after
//!   `publish.max_points` made the new clouds 48 kB). When writes have failed for
//!   [`ack_bound`] of the refused cloud, the writer is recreated (a new GUID: the old clouds go
//!   with the old writer; readers match the new one within milliseconds), counted as a reset.
//!
//! Wire compatibility: the topic, type, reliability (reliable), durability (volatile) and
//! history (keep last 2) are the ones the node always offered; standard subscribers match as
//! before.
//!
//! Limits of what RustDDS exposes: acknowledgement is known only as "everything written so far
//! is acknowledged by all matched reliable readers" (`wait_for_acknowledgments`): the clouds in
//! flight are acknowledged together when it holds, and each one not seen so within its bound
//! counts as not acknowledged. A best-effort reader never
//! acknowledges: delivery to it cannot be confirmed, and the report says so. The writer is a raw
//! RustDDS endpoint of the node's participant (as the services are): ros2-client's `Publisher`
//! hides its DataWriter. The node lists it in its `ros_discovery_info` entry itself
//! ([`CloudWriter::guid`], `Node::add_writer` of the vendored ros2-client), again after a reset.

use std::collections::{BTreeMap, VecDeque};
use std::time::{Duration, Instant};

use rustdds::dds::CreateResult;
use rustdds::no_key::DataWriterCdr;
use rustdds::policy::{Deadline, Durability, History, Reliability, ResourceLimits};
use rustdds::{
    DataWriterStatus, DomainParticipant, GUID, QosPolicies, QosPolicyBuilder, StatusEvented,
    Timestamp, Topic, WriteOptions,
};

use crate::msgs::PointCloud2;

/// Clouds whose outcome the report summarises \[clouds\].
pub const WINDOW: usize = 10;

/// Clouds written and not yet acknowledged at most: two, so that the next cloud is on its way
/// while the last one's acknowledgement comes back (with one, the rate was bound by the
/// acknowledgement latency: 15 against 30 MB/s for 4.8 MB clouds at 10 Hz to a tuned
/// subscriber), and so that repairs are not buried under new bursts.
pub const MAX_IN_FLIGHT: usize = 2;

/// Unacknowledged clouds RustDDS may retain for repair (ResourceLimits `max_samples`).
pub const MAX_UNACKED: i32 = 4;

/// The Deadline the writer offers: it sets RustDDS's repair interval to its fifth, clamped to
/// 1 ms \[s\].
pub const OFFERED_DEADLINE: Duration = Duration::from_millis(5);

/// How long a cloud of `bytes` may wait for its acknowledgement before it counts as not
/// acknowledged: 1 s plus 0.1 s per MB (a reader taking 10 MB/s, below every rate measured with
/// a tuned subscriber in docs/ros_performance.md, stays within it) \[s\].
pub fn ack_bound(bytes: usize) -> Duration {
    Duration::from_secs_f64(1.0 + 0.1 * bytes as f64 / 1e6)
}

/// The environment variable that selects the writer's behaviour for measurements:
/// `OTM_CLOUD_WRITER=plain` writes every cloud at once with RustDDS's defaults (no Deadline, no
/// resource limit, 50 ms blocking), as the node did before [`CloudWriter`]; `benches/ros.rs`
/// compares the two. Anything else, or unset: the flow-controlled writer.
pub const MODE_VAR: &str = "OTM_CLOUD_WRITER";

fn plain_mode() -> bool {
    std::env::var_os(MODE_VAR).is_some_and(|v| v == "plain")
}

/// The QoS of the plain writer (`OTM_CLOUD_WRITER=plain`): the node's QoS before
/// [`CloudWriter`].
pub fn plain_qos() -> QosPolicies {
    QosPolicyBuilder::new()
        .reliability(Reliability::Reliable {
            max_blocking_time: rustdds::Duration::from_millis(50),
        })
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 2 })
        .build()
}

/// The QoS of the cloud writer (see the module docs).
pub fn cloud_qos() -> QosPolicies {
    QosPolicyBuilder::new()
        .reliability(Reliability::Reliable {
            max_blocking_time: rustdds::Duration::ZERO,
        })
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 2 })
        .deadline(Deadline(rustdds::Duration::from(OFFERED_DEADLINE)))
        .resource_limits(ResourceLimits {
            max_samples: MAX_UNACKED,
            max_instances: 1,
            max_samples_per_instance: MAX_UNACKED,
        })
        .build()
}

/// What became of one offered cloud.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Outcome {
    /// Acknowledged by every matched reliable reader, after this long.
    Acked(Duration),
    /// Not acknowledged within its bound by some reliable reader.
    NotAcked,
    /// Replaced by a newer cloud while waiting for the previous one's acknowledgement.
    Skipped,
    /// Written with no reliable reader matched: nothing can confirm it.
    Unconfirmed,
    /// The write failed (the send window was full of unacknowledged clouds).
    Failed,
}

/// Counters and the recent outcomes, for `/diagnostics` (`otm_sim: publisher`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DeliveryReport {
    /// Clouds handed to the writer (written or skipped).
    pub offered: u64,
    /// Clouds written.
    pub written: u64,
    /// Clouds acknowledged by every reliable reader within their bound.
    pub acked: u64,
    /// Clouds not acknowledged within their bound.
    pub not_acked: u64,
    /// Clouds replaced while the previous one was unacknowledged.
    pub skipped: u64,
    /// Failed writes.
    pub failed: u64,
    /// Times the writer was recreated because its send window stayed full (see the module docs).
    pub writer_resets: u64,
    /// Matched reliable readers.
    pub reliable_readers: usize,
    /// Matched best-effort readers.
    pub best_effort_readers: usize,
    /// Outcomes of the last [`WINDOW`] resolved clouds, oldest first.
    pub recent: Vec<Outcome>,
    /// Acknowledgement latency of the last acknowledged cloud \[s\].
    pub last_ack_latency: Option<f64>,
    /// Points in the last cloud acknowledged by every reliable reader (for the advice in the
    /// WARN: a `publish.max_points` that got through).
    pub last_acked_points: Option<usize>,
    /// Points in the last cloud written.
    pub last_written_points: usize,
    /// The acknowledgement bound of the last written cloud \[s\].
    pub ack_bound: f64,
    /// Wall time of the last `write` call (serialization and admission; the sending is done by
    /// RustDDS's own thread) \[s\].
    pub last_write_seconds: f64,
}

impl DeliveryReport {
    /// Clouds in [`DeliveryReport::recent`] with this outcome kind.
    pub fn recent_count(&self, f: impl Fn(&Outcome) -> bool) -> usize {
        self.recent.iter().filter(|o| f(o)).count()
    }
}

struct InFlight {
    sent: Instant,
    bound: Duration,
    points: usize,
}

/// The `~/material_points` writer (see the module docs).
pub struct CloudWriter {
    writer: DataWriterCdr<PointCloud2>,
    participant: DomainParticipant,
    publisher: rustdds::Publisher,
    topic: Topic,
    qos: QosPolicies,
    /// Since when every write has failed (the send window full).
    failing_since: Option<Instant>,
    /// Matched readers and whether each is reliable.
    readers: BTreeMap<GUID, bool>,
    /// Written, not yet acknowledged nor past their bound; oldest first.
    in_flight: VecDeque<InFlight>,
    queued: Option<PointCloud2>,
    report: DeliveryReport,
    /// `OTM_CLOUD_WRITER=plain`: every cloud written at once (for comparison only).
    plain: bool,
}

impl CloudWriter {
    /// A writer on `topic` (the node's `~/material_points`) in `publisher` of `participant`.
    pub fn new(
        participant: &DomainParticipant,
        publisher: &rustdds::Publisher,
        topic: &Topic,
    ) -> CreateResult<Self> {
        let plain = plain_mode();
        let qos = if plain { plain_qos() } else { cloud_qos() };
        let writer =
            publisher.create_datawriter_no_key_cdr::<PointCloud2>(topic, Some(qos.clone()))?;
        Ok(Self {
            writer,
            participant: participant.clone(),
            publisher: publisher.clone(),
            topic: topic.clone(),
            qos,
            failing_since: None,
            readers: BTreeMap::new(),
            in_flight: VecDeque::new(),
            queued: None,
            report: DeliveryReport::default(),
            plain,
        })
    }

    /// Offers a cloud: written now if nothing is in flight, otherwise it waits (replacing a
    /// cloud that was already waiting). Never blocks.
    pub fn offer(&mut self, cloud: PointCloud2, now: Instant) {
        self.report.offered += 1;
        if self.queued.replace(cloud).is_some() {
            self.report.skipped += 1;
            self.resolve(Outcome::Skipped);
        }
        self.poll(now);
    }

    /// The GUID of the current DDS writer (it changes when the writer is recreated).
    pub fn guid(&self) -> GUID {
        use rustdds::RTPSEntity;
        self.writer.guid()
    }

    /// Resolves the cloud in flight (acknowledged, or past its bound) and writes the waiting
    /// one when the way is clear. Call often (the node calls it every loop turn); never blocks.
    pub fn poll(&mut self, now: Instant) {
        self.update_readers();
        if !self.in_flight.is_empty() {
            // Zero timeout: a poll of "everything written is acknowledged by all reliable
            // readers", i.e. every cloud in flight.
            let acked = matches!(
                self.writer.wait_for_acknowledgments(Duration::ZERO),
                Ok(true)
            );
            if acked {
                while let Some(f) = self.in_flight.pop_front() {
                    let latency = now.saturating_duration_since(f.sent);
                    self.report.acked += 1;
                    self.report.last_ack_latency = Some(latency.as_secs_f64());
                    self.report.last_acked_points = Some(f.points);
                    self.resolve(Outcome::Acked(latency));
                }
            } else {
                while let Some(f) = self.in_flight.front()
                    && now.saturating_duration_since(f.sent) > f.bound
                {
                    self.in_flight.pop_front();
                    self.report.not_acked += 1;
                    self.resolve(Outcome::NotAcked);
                }
            }
        }
        if (self.in_flight.len() < MAX_IN_FLIGHT || self.plain)
            && let Some(cloud) = self.queued.take()
        {
            self.write(cloud, now);
        }
    }

    fn write(&mut self, cloud: PointCloud2, now: Instant) {
        let bound = ack_bound(cloud.data.len());
        let points = cloud.width as usize * cloud.height as usize;
        self.report.last_written_points = points;
        self.report.ack_bound = bound.as_secs_f64();
        let start = Instant::now();
        let result = self
            .writer
            .write_with_options(cloud, WriteOptions::from(Some(Timestamp::now())));
        self.report.last_write_seconds = start.elapsed().as_secs_f64();
        match result {
            Ok(_) => {
                self.failing_since = None;
                self.report.written += 1;
                if self.report.reliable_readers == 0 {
                    self.resolve(Outcome::Unconfirmed);
                } else {
                    self.in_flight.push_back(InFlight {
                        sent: now,
                        bound,
                        points,
                    });
                }
            }
            Err(_) => {
                self.report.failed += 1;
                self.resolve(Outcome::Failed);
                let since = *self.failing_since.get_or_insert(now);
                if !self.plain && now.saturating_duration_since(since) >= bound {
                    self.reset();
                }
            }
        }
    }

    /// Replaces the writer by a new one (same topic and QoS): the clouds its send window held
    /// unacknowledged go with the old one. The clouds in flight count as not acknowledged.
    fn reset(&mut self) {
        let new = match self
            .publisher
            .create_datawriter_no_key_cdr::<PointCloud2>(&self.topic, Some(self.qos.clone()))
        {
            Ok(w) => w,
            Err(e) => {
                eprintln!("~/material_points writer not recreated: {e:?}");
                return;
            }
        };
        drop(std::mem::replace(&mut self.writer, new));
        while self.in_flight.pop_front().is_some() {
            self.report.not_acked += 1;
            self.resolve(Outcome::NotAcked);
        }
        self.failing_since = None;
        self.report.writer_resets += 1;
        // The new writer reports its own matches.
        self.readers.clear();
        self.report.reliable_readers = 0;
        self.report.best_effort_readers = 0;
    }

    fn resolve(&mut self, outcome: Outcome) {
        self.report.recent.push(outcome);
        if self.report.recent.len() > WINDOW {
            let excess = self.report.recent.len() - WINDOW;
            self.report.recent.drain(..excess);
        }
    }

    fn update_readers(&mut self) {
        let mut changed = false;
        // Bounded: the status channel holds what happened since the last call.
        for _ in 0..10_000 {
            let Some(status) = self.writer.try_recv_status() else {
                break;
            };
            if let DataWriterStatus::PublicationMatched {
                current, reader, ..
            } = status
            {
                if current.count_change() > 0 {
                    self.readers.entry(reader).or_insert(true);
                    changed = true;
                } else if current.count_change() < 0 {
                    self.readers.remove(&reader);
                    changed = true;
                }
            }
        }
        if changed {
            let discovered = self.participant.discovered_readers();
            for (guid, reliable) in self.readers.iter_mut() {
                if let Some(d) = discovered
                    .iter()
                    .find(|d| d.reader_proxy.remote_reader_guid == *guid)
                {
                    *reliable = d.subscription_topic_data.qos().is_reliable();
                }
            }
            self.report.reliable_readers = self.readers.values().filter(|r| **r).count();
            self.report.best_effort_readers = self.readers.len() - self.report.reliable_readers;
        }
    }

    /// The counters and recent outcomes.
    pub fn report(&self) -> &DeliveryReport {
        &self.report
    }

    /// Clouds waiting for their acknowledgement.
    pub fn in_flight(&self) -> usize {
        self.in_flight.len()
    }
}

/// The level (`diagnostic_level` value) and message of the `otm_sim: publisher` status.
pub fn publisher_status(r: &DeliveryReport) -> (u8, String) {
    use crate::msgs::diagnostic_level::{OK, WARN};
    let n = r.recent.len();
    let not_acked = r.recent_count(|o| *o == Outcome::NotAcked);
    let skipped = r.recent_count(|o| *o == Outcome::Skipped);
    let failed = r.recent_count(|o| *o == Outcome::Failed);
    let readers =
        |k: usize, kind: &str| format!("{k} {kind} subscriber{}", if k == 1 { "" } else { "s" });
    let mut reasons = Vec::new();
    if not_acked > 0 {
        reasons.push(format!(
            "material_points: {not_acked} of the last {n} clouds not acknowledged by {} within {:.1} s",
            readers(r.reliable_readers.max(1), "reliable"),
            r.ack_bound
        ));
    }
    if failed > 0 {
        reasons.push(format!(
            "material_points: {failed} of the last {n} clouds not written: {MAX_UNACKED} earlier \
             ones still not acknowledged by {}",
            readers(r.reliable_readers.max(1), "reliable")
        ));
    }
    if skipped > 0 {
        reasons.push(format!(
            "{skipped} of the last {n} clouds skipped while the previous one was unacknowledged \
             (a reliable subscriber is slower than the publish rate)"
        ));
    }
    if !reasons.is_empty() {
        if not_acked > 0 || failed > 0 {
            reasons.push(format!(
                "fix: raise the subscriber's socket receive buffer (Cyclone DDS: CYCLONEDDS_URI \
                 SocketReceiveBufferSize min=\"16MB\", after sysctl net.core.rmem_max=67108864) \
                 or set publish.max_points (e.g. ros2 param set <node> publish.max_points {})",
                suggested_max_points(r)
            ));
        }
        return (WARN, reasons.join("; "));
    }
    let message = match (r.reliable_readers, r.best_effort_readers) {
        (0, 0) => format!("no subscribers; {} clouds written", r.written),
        (0, b) => format!(
            "{} clouds written; delivery to {} cannot be confirmed (best effort: no acknowledgements)",
            r.written,
            readers(b, "best-effort")
        ),
        (k, 0) => format!(
            "{} clouds written; acknowledged by {}",
            r.written,
            readers(k, "reliable")
        ),
        (k, b) => format!(
            "{} clouds written; acknowledged by {}; delivery to {} cannot be confirmed",
            r.written,
            readers(k, "reliable"),
            readers(b, "best-effort")
        ),
    };
    (OK, message)
}

/// The largest cloud measured to reach a stock Cyclone DDS subscriber (default socket receive
/// buffer) whole at 30 Hz on loopback: 1e4 points (0.24 MB; docs/ros_performance.md table 1,
/// where 1e5 points got 21 % through) \[points\].
pub const STOCK_SUBSCRIBER_POINTS: usize = 10_000;

/// The `publish.max_points` the WARN suggests: the size of the last cloud every reliable reader
/// acknowledged, if smaller than the clouds now written; otherwise the measured
/// [`STOCK_SUBSCRIBER_POINTS`], and at most half the current cloud \[points\].
pub fn suggested_max_points(r: &DeliveryReport) -> usize {
    match r.last_acked_points {
        Some(a) if a > 0 && a < r.last_written_points => a,
        _ if r.last_written_points > 1 => STOCK_SUBSCRIBER_POINTS.min(r.last_written_points / 2),
        _ => STOCK_SUBSCRIBER_POINTS,
    }
}

/// Keeps the last `n` values (for per-tick timings in the report).
#[derive(Clone, Debug, Default)]
pub struct Recent {
    values: VecDeque<f64>,
}

impl Recent {
    /// Adds a value, keeping the last [`WINDOW`] \* 3.
    pub fn push(&mut self, v: f64) {
        self.values.push_back(v);
        while self.values.len() > 3 * WINDOW {
            self.values.pop_front();
        }
    }

    /// The mean, 0 when empty.
    pub fn mean(&self) -> f64 {
        if self.values.is_empty() {
            0.0
        } else {
            self.values.iter().sum::<f64>() / self.values.len() as f64
        }
    }

    /// The largest, 0 when empty.
    pub fn max(&self) -> f64 {
        self.values.iter().copied().fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(recent: Vec<Outcome>, reliable: usize, best_effort: usize) -> DeliveryReport {
        DeliveryReport {
            recent,
            reliable_readers: reliable,
            best_effort_readers: best_effort,
            ack_bound: 1.5,
            written: 7,
            ..DeliveryReport::default()
        }
    }

    #[test]
    fn status_warns_with_counts_and_says_best_effort_is_unconfirmed() {
        let mut recent = vec![Outcome::Acked(Duration::from_millis(3)); 7];
        recent.extend([Outcome::NotAcked; 3]);
        let (level, msg) = publisher_status(&report(recent, 1, 0));
        assert_eq!(level, crate::msgs::diagnostic_level::WARN);
        assert!(
            msg.contains("material_points: 3 of the last 10 clouds not acknowledged by 1 reliable subscriber within 1.5 s"),
            "{msg}"
        );
        // The WARN names both remedies.
        for fix in [
            "SocketReceiveBufferSize",
            "net.core.rmem_max",
            "publish.max_points 10000",
        ] {
            assert!(msg.contains(fix), "{fix}: {msg}");
        }
        let (level, msg) = publisher_status(&report(vec![Outcome::Unconfirmed; 4], 0, 2));
        assert_eq!(level, crate::msgs::diagnostic_level::OK);
        assert!(
            msg.contains("delivery to 2 best-effort subscribers cannot be confirmed"),
            "{msg}"
        );
        let (level, msg) = publisher_status(&report(vec![Outcome::Skipped], 1, 0));
        assert_eq!(level, crate::msgs::diagnostic_level::WARN);
        assert!(msg.contains("1 of the last 1 clouds skipped"), "{msg}");
        let (level, _) = publisher_status(&report(vec![Outcome::Acked(Duration::ZERO); 3], 1, 0));
        assert_eq!(level, crate::msgs::diagnostic_level::OK);
    }

    #[test]
    fn the_suggested_max_points_is_the_last_size_that_got_through() {
        let mut r = report(vec![Outcome::NotAcked], 1, 0);
        // Nothing acknowledged yet, 3e5-point clouds: the measured stock-subscriber size.
        r.last_written_points = 300_000;
        assert_eq!(suggested_max_points(&r), STOCK_SUBSCRIBER_POINTS);
        // Small clouds that still fail: at most half of them.
        r.last_written_points = 8_000;
        assert_eq!(suggested_max_points(&r), 4_000);
        // 5e4-point clouds were acknowledged before the clouds grew: that size.
        r.last_written_points = 300_000;
        r.last_acked_points = Some(50_000);
        assert_eq!(suggested_max_points(&r), 50_000);
        let (_, msg) = publisher_status(&r);
        assert!(msg.contains("publish.max_points 50000"), "{msg}");
        // Not a failure of delivery (skipped only): no advice.
        let (_, msg) = publisher_status(&report(vec![Outcome::Skipped], 1, 0));
        assert!(!msg.contains("fix:"), "{msg}");
    }

    #[test]
    fn ack_bound_grows_with_size() {
        assert_eq!(ack_bound(0), Duration::from_secs(1));
        // 24 MB (1e6 points): 1 s + 2.4 s.
        assert!((ack_bound(24_000_000).as_secs_f64() - 3.4).abs() < 1e-9);
    }
}
