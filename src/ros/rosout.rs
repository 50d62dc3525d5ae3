//! The node's log: each line goes to `/rosout` (`rcl_interfaces/msg/Log`, reliable, transient
//! local, keep last 1000 as rcl's `rcl_qos_profile_rosout_default`), to the recorder as the very
//! same message (so a bag holds the node's `/rosout`), and to stderr in rclcpp's console format
//! (`[WARN] [<unix time>] [<node>]: <text>`).
//!
//! The writer is the node's own: ros2-client's built-in `/rosout` writer keeps only the last
//! line (keep last 1), so a late subscriber (`ros2 topic echo /rosout` started after the node)
//! got one line where rcl's profile promises the last 1000.
//!
//! Lines that strangers can cause (a malformed request, a rejected parameter) go through
//! [`Rosout::log_limited`]: per kind of line, a burst of [`BURST`] and then one a second at
//! most; what was suppressed is counted and said in the next line of that kind (or by
//! [`Rosout::flush_suppressed`]), so 8,600 malformed requests a minute give ~70 lines, not 8,600.

use std::cell::RefCell;
use std::collections::HashMap;
use std::time::{Duration, Instant};

use ros2_client::Publisher;

use super::tap::Tap;
use crate::msgs::{Log, RosMessage, Time};

/// The ROS name of the log topic.
pub const ROSOUT: &str = "/rosout";

/// Lines of one kind logged at once before the rate limit applies \[lines\].
pub const BURST: u32 = 10;

/// Lines of one kind per second once the burst is spent \[1/s\].
pub const REFILL_PER_SECOND: f64 = 1.0;

/// A token bucket per kind of line, with the count of what it suppressed.
#[derive(Debug)]
struct Bucket {
    tokens: f64,
    last: Instant,
    suppressed: u64,
    /// Level and a sample of the last suppressed line (for the summary).
    level: u8,
}

/// Writes the node's log lines.
pub struct Rosout {
    writer: Option<Publisher<Log>>,
    name: String,
    buckets: RefCell<HashMap<&'static str, Bucket>>,
}

fn label(level: u8) -> &'static str {
    use crate::msgs::log_level as l;
    match level {
        x if x >= l::FATAL => "FATAL",
        x if x >= l::ERROR => "ERROR",
        x if x >= l::WARN => "WARN",
        x if x >= l::INFO => "INFO",
        _ => "DEBUG",
    }
}

impl Rosout {
    /// Logs as `name` through `writer` (None: stderr and the recorder only).
    pub fn new(writer: Option<Publisher<Log>>, name: &str) -> Self {
        Self {
            writer,
            name: name.to_owned(),
            buckets: RefCell::new(HashMap::new()),
        }
    }

    /// One log line at `level` (a [`crate::msgs::log_level`] constant), stamped with the wall
    /// clock (as rclcpp without `use_sim_time`); `file` and `line` are the caller's.
    #[track_caller]
    pub fn log(&self, tap: &mut Option<Box<dyn Tap>>, level: u8, msg: &str) {
        let at = std::panic::Location::caller();
        self.write(tap, level, msg, at);
    }

    /// Like [`Self::log`], rate-limited per `kind`: at most [`BURST`] lines at once, then
    /// [`REFILL_PER_SECOND`]; the next line logged says how many were suppressed before it.
    #[track_caller]
    pub fn log_limited(
        &self,
        tap: &mut Option<Box<dyn Tap>>,
        kind: &'static str,
        level: u8,
        msg: &str,
    ) {
        let at = std::panic::Location::caller();
        let now = Instant::now();
        let suppressed = {
            let mut buckets = self.buckets.borrow_mut();
            let b = buckets.entry(kind).or_insert(Bucket {
                tokens: BURST as f64,
                last: now,
                suppressed: 0,
                level,
            });
            let dt = now.duration_since(b.last).as_secs_f64();
            b.tokens = (b.tokens + dt * REFILL_PER_SECOND).min(BURST as f64);
            b.last = now;
            if b.tokens < 1.0 {
                b.suppressed += 1;
                b.level = b.level.max(level);
                return;
            }
            b.tokens -= 1.0;
            std::mem::take(&mut b.suppressed)
        };
        if suppressed > 0 {
            let text = format!("{msg} ({suppressed} similar lines suppressed before this one)");
            self.write(tap, level, &text, at);
        } else {
            self.write(tap, level, msg, at);
        }
    }

    /// Says how many lines of each kind were suppressed and not yet reported (call it now and
    /// then: a flood that stopped is still counted).
    #[track_caller]
    pub fn flush_suppressed(&self, tap: &mut Option<Box<dyn Tap>>, older_than: Duration) {
        let at = std::panic::Location::caller();
        let now = Instant::now();
        let pending: Vec<(&'static str, u64, u8)> = self
            .buckets
            .borrow_mut()
            .iter_mut()
            .filter(|(_, b)| b.suppressed > 0 && now.duration_since(b.last) >= older_than)
            .map(|(k, b)| (*k, std::mem::take(&mut b.suppressed), b.level))
            .collect();
        for (kind, n, level) in pending {
            self.write(
                tap,
                level,
                &format!("{n} more '{kind}' lines suppressed (rate limit: {BURST} at once, then {REFILL_PER_SECOND}/s)"),
                at,
            );
        }
    }

    fn write(
        &self,
        tap: &mut Option<Box<dyn Tap>>,
        level: u8,
        msg: &str,
        at: &std::panic::Location<'_>,
    ) {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as i64);
        let m = Log {
            stamp: Time::from_nanos(nanos),
            level,
            name: self.name.clone(),
            msg: msg.to_owned(),
            file: at.file().to_owned(),
            function: "otm_sim::ros::node::run".to_owned(),
            line: at.line(),
        };
        if let Some(t) = tap.as_mut()
            && let Ok(bytes) = m.to_cdr()
        {
            t.message(ROSOUT, Log::ROS_NAME, &bytes, nanos);
        }
        eprintln!(
            "[{}] [{:.9}] [{}]: {msg}",
            label(level),
            nanos as f64 * 1e-9,
            self.name
        );
        if let Some(w) = &self.writer
            && let Err(e) = w.publish(m)
        {
            eprintln!("/rosout not published: {e:?}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tap that counts /rosout lines.
    struct Lines(std::sync::Arc<std::sync::Mutex<Vec<String>>>);

    impl Tap for Lines {
        fn message(&mut self, topic: &str, _: &str, cdr: &[u8], _: i64) {
            if topic == ROSOUT {
                let m = Log::from_cdr(cdr).unwrap();
                self.0.lock().unwrap().push(m.msg);
            }
        }
        fn state(&self) -> super::super::diagnostics::RecorderState {
            super::super::diagnostics::RecorderState::Disabled
        }
    }

    /// A flood of one kind gives the burst, then lines at the refill rate; every suppressed
    /// line is counted, in the next line or the flush. Another kind is not held back.
    #[test]
    fn a_flood_is_rate_limited_and_counted() {
        let lines = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let mut tap: Option<Box<dyn Tap>> = Some(Box::new(Lines(lines.clone())));
        let r = Rosout::new(None, "t");
        let start = Instant::now();
        let n = 5000;
        for i in 0..n {
            r.log_limited(
                &mut tap,
                "malformed",
                crate::msgs::log_level::WARN,
                &format!("bad {i}"),
            );
        }
        r.log_limited(
            &mut tap,
            "other",
            crate::msgs::log_level::WARN,
            "other kind",
        );
        let elapsed = start.elapsed().as_secs_f64();
        r.flush_suppressed(&mut tap, Duration::ZERO);
        let got = lines.lock().unwrap().clone();
        // The burst, plus what refilled while the loop ran (1/s), plus "other" and the flush.
        let allowed = BURST as usize + (elapsed * REFILL_PER_SECOND).ceil() as usize;
        assert!(got.len() <= allowed + 2, "{} lines for {n}", got.len());
        assert!(got.len() >= BURST as usize + 2);
        assert!(got.contains(&"other kind".to_string()));
        let counted: u64 = got
            .iter()
            .filter_map(|l| {
                l.split_once(" more 'malformed' lines suppressed")
                    .map(|(n, _)| n)
                    .or_else(|| {
                        l.split_once(" (")
                            .and_then(|(_, rest)| rest.split_once(" similar lines suppressed"))
                            .map(|(n, _)| n)
                    })
                    .map(|n| n.parse::<u64>().unwrap())
            })
            .sum();
        let shown = got.iter().filter(|l| l.starts_with("bad ")).count() as u64;
        assert_eq!(shown + counted, n, "{got:?}");
    }
}
