//! `/diagnostics` in the diagnostic_updater conventions: one `DiagnosticArray` per period with
//! one status per task, named `<node>: <task>` (`otm_sim: solver`, `otm_sim: timing`,
//! `otm_sim: publisher`, `otm_sim: parameters`, `otm_sim: recorder`), `hardware_id` the node's
//! fully qualified name, a level with a reason in `message`, and values whose keys carry units.

use crate::msgs::sim_srv::simulation_state;
use crate::msgs::{DiagnosticArray, DiagnosticStatus, Header, KeyValue, Time, diagnostic_level};

use super::delivery::{self, DeliveryReport};
use super::service::ServerStats;
use super::tick_loop::TickOutput;

/// The `/diagnostics` bound on the mass ledger's residual `mass drift [1]`: ERROR above it
/// (docs/numerics.md, "Decay and the mass ledger").
pub const MASS_DRIFT_BOUND: f64 = 1e-12;

/// The recorder's state as the node reports it (filled by whoever runs the recorder).
#[derive(Clone, Debug, Default, PartialEq)]
pub enum RecorderState {
    /// Not configured (`recording.enabled: false`).
    #[default]
    Disabled,
    /// Recording into `path`.
    Recording {
        /// The bag directory.
        path: String,
        /// Messages written.
        messages: u64,
        /// Bytes written.
        bytes: u64,
        /// Messages dropped because the writer fell behind (its queue was full).
        dropped: u64,
    },
    /// Stopped by a fault (full disk, unwritable path); the simulation goes on.
    Failed(String),
}

/// Publisher-side counters and per-tick timings of `~/material_points`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PublisherStats {
    /// Point clouds offered to the writer.
    pub clouds: u64,
    /// Size of the last cloud \[bytes\].
    pub last_cloud_bytes: usize,
    /// Points in the last cloud.
    pub last_cloud_points: usize,
    /// Material points in the simulation when the last cloud was built.
    pub points_in_simulation: usize,
    /// The last cloud carried every `decimation_stride`-th MP (1: all; `publish.max_points`).
    pub decimation_stride: usize,
    /// `publish.max_points` when the last cloud was built (0: no limit).
    pub max_points: usize,
    /// Delivery counters and recent outcomes (see [`super::delivery`]).
    pub delivery: DeliveryReport,
    /// Building the last cloud from the snapshot: mean and max over recent ticks \[s\].
    pub build_seconds: (f64, f64),
    /// The writer's `write` call (serialization, admission): mean and max \[s\].
    pub write_seconds: (f64, f64),
    /// Handing the cloud to the recorder (serialization, queueing): mean and max \[s\].
    pub record_seconds: (f64, f64),
}

/// Everything a diagnostics message is made from.
pub struct DiagnosticsInput<'a> {
    /// Node base name (status-name prefix).
    pub node_name: &'a str,
    /// Fully qualified node name (`hardware_id`).
    pub node_fqn: &'a str,
    /// The last tick, if any yet.
    pub tick: Option<&'a TickOutput>,
    /// Requested tick rate \[Hz\].
    pub rate_hz: f64,
    /// Requested real-time factor \[1\].
    pub real_time_factor: f64,
    /// Publisher counters.
    pub publisher: &'a PublisherStats,
    /// Parameter-service counters.
    pub services: ServerStats,
    /// The WARNs the node logged on /rosout (rejected sets, dropped requests, changes the
    /// simulation refused).
    pub warnings: &'a Warnings,
    /// Recorder state.
    pub recorder: &'a RecorderState,
    /// Stamp (simulation time).
    pub stamp: Time,
}

/// The node's WARN log in numbers, for /diagnostics.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Warnings {
    /// WARNs logged since start.
    pub count: u64,
    /// The last one (at most [`Warnings::MAX_LEN`] bytes).
    pub last: String,
}

impl Warnings {
    /// The longest `last` kept \[bytes\].
    pub const MAX_LEN: usize = 512;

    /// Counts a WARN and keeps its text (cut at a character boundary below `MAX_LEN`).
    pub fn push(&mut self, message: &str) {
        self.count += 1;
        let mut end = message.len().min(Self::MAX_LEN);
        while !message.is_char_boundary(end) {
            end -= 1;
        }
        self.last = message[..end].to_owned();
    }
}

fn kv(key: &str, value: impl ToString) -> KeyValue {
    KeyValue {
        key: key.to_owned(),
        value: value.to_string(),
    }
}

fn g(v: f64) -> String {
    format!("{v:.6e}")
}

/// Builds the message.
pub fn build(input: &DiagnosticsInput) -> DiagnosticArray {
    let status = |task: &str, level: u8, message: String, values: Vec<KeyValue>| DiagnosticStatus {
        level,
        name: format!("{}: {task}", input.node_name),
        message,
        hardware_id: input.node_fqn.to_owned(),
        values,
    };
    let mut out = Vec::new();
    match input.tick {
        None => {
            out.push(status(
                "solver",
                diagnostic_level::STALE,
                "no tick yet".into(),
                vec![],
            ));
            out.push(status(
                "timing",
                diagnostic_level::STALE,
                "no tick yet".into(),
                vec![],
            ));
        }
        Some(t) => {
            let s = &t.summary;
            let d = s.dimension.max(1);
            let (mut level, mut reasons) = (diagnostic_level::OK, Vec::<String>::new());
            let mut warn = |l: u8, r: String| {
                level = level.max(l);
                reasons.push(r);
            };
            if let Some(e) = &t.error {
                warn(diagnostic_level::ERROR, format!("solver error: {e}"));
            }
            if s.under_resolved {
                warn(
                    diagnostic_level::WARN,
                    "under-resolved (paper eqs. 47-48 violated)".into(),
                );
            }
            if s.rejected_steps > 0 {
                warn(
                    diagnostic_level::WARN,
                    format!(
                        "{} inverted steps retried with a smaller dt",
                        s.rejected_steps
                    ),
                );
            }
            if s.mass_drift_max.is_nan() || s.mass_drift_max > MASS_DRIFT_BOUND {
                // The ledger balances to round-off after every step (compensated sums:
                // solver::ledger, about 1e-16); a residual above the bound once is a bug worth
                // an ERROR, and it stays one until a reset (the largest since then).
                warn(
                    diagnostic_level::ERROR,
                    format!(
                        "mass drift {:.3e} exceeds {MASS_DRIFT_BOUND:e} (largest since the start or reset)",
                        s.mass_drift_max
                    ),
                );
            }
            // The solver says which bound set dt; a simulation that does not (None) gets the
            // smallest finite limit.
            let limit = if s.dt_limited_by == crate::solver::DtLimit::None {
                [
                    ("diffusive", s.dt_limit_diffusive),
                    ("advective", s.dt_limit_advective),
                    ("displacement", s.dt_limit_displacement),
                    ("wall", s.dt_limit_wall),
                ]
                .into_iter()
                .filter(|(_, v)| v.is_finite() && *v > 0.0)
                .min_by(|a, b| a.1.total_cmp(&b.1))
            } else {
                Some((s.dt_limited_by.as_str(), s.dt))
            };
            let state = match t.state {
                simulation_state::PLAYING => "playing",
                simulation_state::PAUSED => "paused",
                simulation_state::STOPPED => "stopped",
                _ => "quitting",
            };
            let message = if reasons.is_empty() {
                match limit {
                    Some((name, _)) => format!("{state}; dt set by the {name} limit"),
                    None => state.to_string(),
                }
            } else {
                reasons.join("; ")
            };
            out.push(status(
                "solver",
                level,
                message,
                vec![
                    kv("state", state),
                    kv("sim time [s]", g(s.time)),
                    kv("step", s.step),
                    kv("dt [s]", g(s.dt)),
                    kv("dt limit diffusive [s]", g(s.dt_limit_diffusive)),
                    kv("dt limit advective [s]", g(s.dt_limit_advective)),
                    kv("dt limit displacement [s]", g(s.dt_limit_displacement)),
                    kv("dt limit wall [s]", g(s.dt_limit_wall)),
                    kv(
                        "dt limited by",
                        limit.map_or("none".to_string(), |(n, _)| n.to_string()),
                    ),
                    kv("substeps per tick", t.substeps),
                    kv("kappa [m^2/s]", g(s.kappa)),
                    kv("nodes", s.node_count),
                    kv("material points", s.point_count),
                    kv("total mass [kg]", g(s.total_mass)),
                    kv("mass injected [kg]", g(s.mass_injected)),
                    kv("mass removed [kg]", g(s.mass_removed)),
                    kv("mass decayed [kg]", g(s.mass_decayed)),
                    kv("mass drift [1]", g(s.mass_drift)),
                    kv(&format!("mean density [kg/m^{d}]"), g(s.mean_density)),
                    kv(&format!("occupied volume [m^{d}]"), g(s.occupied_volume)),
                    kv("max node radius [m]", g(s.max_node_radius)),
                    kv("second moment [kg m^2]", g(s.second_moment)),
                    kv("min det F [1]", g(s.min_det_f)),
                    kv("newton iterations max", s.newton_iterations_max),
                    kv("newton fallbacks", s.newton_fallbacks),
                    kv("neighbourhood growths", s.neighborhood_growths),
                    kv("shape solves failed in the last step", s.failed_solves),
                    kv("largest neighbourhood [nodes]", s.neighbors_max),
                    kv("rebuilds", s.rebuilds),
                    kv("rejected steps", s.rejected_steps),
                    kv("nodes projected", s.nodes_projected),
                    kv("under resolved", s.under_resolved),
                ],
            ));

            let playing = t.state == simulation_state::PLAYING;
            let period = 1.0 / input.rate_hz;
            // Mean wall time of one solver step of the last tick.
            let step_ms = t.step_wall / t.substeps.max(1) as f64 * 1e3;
            let (level, message) = if !playing {
                (diagnostic_level::OK, format!("{state}: not ticking"))
            } else if t.advanced_seconds < t.requested_seconds || t.step_wall > period {
                // Behind: the last tick's budget ran out before its simulated time was reached
                // (the tick rate holds, the real-time factor drops), or a single step took longer
                // than the period (the tick came late).
                let mut cause = if t.step_wall > period {
                    format!(
                        "steps of {step_ms:.1} ms, {} took {:.1} ms > period {:.1} ms",
                        t.substeps.max(1),
                        t.step_wall * 1e3,
                        period * 1e3
                    )
                } else {
                    format!(
                        "steps of {step_ms:.1} ms, {} per tick in a budget of {:.1} ms",
                        t.substeps,
                        t.budget_seconds * 1e3
                    )
                };
                if s.failed_solves > 0 {
                    // What makes a step slow: each failed solve is redone with more nodes.
                    cause += &format!(
                        "; {} shape-function solves failed in the last step",
                        s.failed_solves
                    );
                }
                (
                    diagnostic_level::WARN,
                    format!(
                        "solver behind: real-time factor {:.3} of {:.3}; {cause}",
                        t.achieved_rtf, input.real_time_factor
                    ),
                )
            } else if t.dropped_outputs > 0 {
                (
                    diagnostic_level::WARN,
                    format!(
                        "{} tick outputs dropped (publisher behind)",
                        t.dropped_outputs
                    ),
                )
            } else {
                (diagnostic_level::OK, "keeping up".into())
            };
            out.push(status(
                "timing",
                level,
                message,
                vec![
                    kv("tick", t.tick),
                    kv("tick rate requested [Hz]", g(input.rate_hz)),
                    kv("tick rate achieved [Hz]", g(t.achieved_rate_hz)),
                    kv("real-time factor requested [1]", g(input.real_time_factor)),
                    kv("real-time factor achieved [1]", g(t.achieved_rtf)),
                    kv("sim time requested per tick [s]", g(t.requested_seconds)),
                    kv("sim time advanced last tick [s]", g(t.advanced_seconds)),
                    kv("step time [ms]", format!("{:.3}", t.step_wall * 1e3)),
                    kv("mean substep time [ms]", format!("{step_ms:.3}")),
                    kv(
                        "solver budget per tick [ms]",
                        format!("{:.3}", t.budget_seconds * 1e3),
                    ),
                    kv("short ticks", t.short_ticks),
                    kv("late ticks", t.late_ticks),
                    kv("dropped outputs", t.dropped_outputs),
                ],
            ));
        }
    }

    let p = input.publisher;
    let d = &p.delivery;
    let (level, mut message) = delivery::publisher_status(d);
    if p.decimation_stride > 1 {
        message.push_str(&format!(
            "; clouds carry every {}-th material point ({} of {}, publish.max_points {})",
            p.decimation_stride, p.last_cloud_points, p.points_in_simulation, p.max_points
        ));
    }
    let ms = |v: f64| format!("{:.3}", v * 1e3);
    out.push(status(
        "publisher",
        level,
        message,
        vec![
            kv("clouds offered", p.clouds),
            kv("clouds written", d.written),
            kv("clouds acknowledged", d.acked),
            kv("clouds not acknowledged", d.not_acked),
            kv("clouds skipped", d.skipped),
            kv("failed writes", d.failed),
            kv("writer resets", d.writer_resets),
            kv("reliable subscribers", d.reliable_readers),
            kv("best-effort subscribers", d.best_effort_readers),
            kv(
                "last acknowledgement latency [ms]",
                d.last_ack_latency.map_or("none".to_string(), ms),
            ),
            kv("acknowledgement bound [s]", format!("{:.3}", d.ack_bound)),
            kv("last cloud size [bytes]", p.last_cloud_bytes),
            kv("last cloud points", p.last_cloud_points),
            kv("points published", p.last_cloud_points),
            kv("points in the simulation", p.points_in_simulation),
            kv("decimation stride", p.decimation_stride.max(1)),
            kv("max points", p.max_points),
            kv("cloud build mean [ms]", ms(p.build_seconds.0)),
            kv("cloud build max [ms]", ms(p.build_seconds.1)),
            kv("cloud write mean [ms]", ms(p.write_seconds.0)),
            kv("cloud write max [ms]", ms(p.write_seconds.1)),
            kv("cloud record mean [ms]", ms(p.record_seconds.0)),
            kv("cloud record max [ms]", ms(p.record_seconds.1)),
        ],
    ));

    let sv = input.services;
    out.push(status(
        "parameters",
        if sv.malformed > 0 {
            diagnostic_level::WARN
        } else {
            diagnostic_level::OK
        },
        if sv.malformed > 0 {
            format!("{} malformed service requests dropped", sv.malformed)
        } else {
            "ok".into()
        },
        vec![
            kv("requests answered", sv.answered),
            kv("malformed requests", sv.malformed),
            kv(
                "replies sent before the client's reader matched",
                sv.unmatched_replies,
            ),
            kv("warnings", input.warnings.count),
            kv("last warning", &input.warnings.last),
        ],
    ));

    out.push(match input.recorder {
        RecorderState::Disabled => status(
            "recorder",
            diagnostic_level::OK,
            "disabled".into(),
            vec![kv("state", "disabled")],
        ),
        RecorderState::Recording {
            path,
            messages,
            bytes,
            dropped,
        } => status(
            "recorder",
            if *dropped > 0 {
                diagnostic_level::WARN
            } else {
                diagnostic_level::OK
            },
            if *dropped > 0 {
                format!("recorder falling behind: {dropped} messages dropped ({path})")
            } else {
                format!("recording to {path}")
            },
            vec![
                kv("state", "recording"),
                kv("bag", path),
                kv("messages", messages),
                kv("size [bytes]", bytes),
                kv("dropped messages", dropped),
            ],
        ),
        RecorderState::Failed(reason) => status(
            "recorder",
            diagnostic_level::ERROR,
            format!("recorder stopped: {reason}"),
            vec![kv("state", "failed")],
        ),
    });

    DiagnosticArray {
        header: Header {
            stamp: input.stamp,
            frame_id: String::new(),
        },
        status: out,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros::tick_loop::StepReport;

    /// The diagnostics of one tick of node `/otm_sim` at 30 Hz, real-time factor 1, no publisher
    /// or service traffic.
    fn build_for(tick: &TickOutput, recorder: &RecorderState) -> DiagnosticArray {
        build(&DiagnosticsInput {
            node_name: "otm_sim",
            node_fqn: "/otm_sim",
            tick: Some(tick),
            rate_hz: 30.0,
            real_time_factor: 1.0,
            publisher: &PublisherStats::default(),
            services: ServerStats::default(),
            warnings: &Warnings::default(),
            recorder,
            stamp: Time::default(),
        })
    }

    #[test]
    fn names_levels_and_units() {
        let tick = TickOutput {
            tick: 10,
            summary: StepReport {
                dt_limit_diffusive: 1e-3,
                dt_limit_advective: f64::INFINITY,
                dt_limit_displacement: 5e-3,
                rejected_steps: 2,
                dimension: 3,
                ..StepReport::default()
            },
            state: simulation_state::PLAYING,
            step_wall: 0.5,
            ..TickOutput::default()
        };
        let a = build_for(&tick, &RecorderState::Failed("disk full".into()));
        let names: Vec<&str> = a.status.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "otm_sim: solver",
                "otm_sim: timing",
                "otm_sim: publisher",
                "otm_sim: parameters",
                "otm_sim: recorder"
            ]
        );
        assert_eq!(a.status[0].level, diagnostic_level::WARN);
        assert!(a.status[0].message.contains("2 inverted steps"));
        assert!(
            a.status[0]
                .values
                .iter()
                .any(|k| k.key == "dt limited by" && k.value == "diffusive")
        );
        assert!(a.status[0].values.iter().any(|k| k.key == "kappa [m^2/s]"));
        assert_eq!(a.status[1].level, diagnostic_level::WARN);
        assert!(a.status[1].message.contains("behind"));
        assert_eq!(a.status[4].level, diagnostic_level::ERROR);
        assert!(a.status.iter().all(|s| s.hardware_id == "/otm_sim"));
    }

    /// The solver's own `dt_limited_by` wins over the smallest limit (which does not know a step
    /// cut to the end of a tick): a step set by the concave wall's eq. 48 says "wall", at OK level.
    #[test]
    fn the_solvers_dt_limit_reason_is_reported() {
        let tick = TickOutput {
            tick: 3,
            summary: StepReport {
                dt: 2e-3,
                dt_limit_diffusive: 1e-2,
                dt_limit_advective: f64::INFINITY,
                dt_limit_displacement: 5e-3,
                dt_limit_wall: 2e-3,
                dt_limited_by: crate::solver::DtLimit::Wall,
                dimension: 3,
                ..StepReport::default()
            },
            state: simulation_state::PLAYING,
            ..TickOutput::default()
        };
        let a = build_for(&tick, &RecorderState::Disabled);
        let solver = &a.status[0];
        assert_eq!(solver.level, diagnostic_level::OK, "{}", solver.message);
        assert!(
            solver.message.contains("dt set by the wall limit"),
            "{}",
            solver.message
        );
        let value = |key: &str| {
            solver
                .values
                .iter()
                .find(|k| k.key == key)
                .map(|k| k.value.clone())
        };
        assert_eq!(value("dt limited by").as_deref(), Some("wall"));
        assert!(value("dt limit wall [s]").is_some());
    }

    /// A tick cut short by its budget turns the timing status WARN, naming the achieved
    /// and requested real-time factors and the step time; a tick that advanced all it asked for
    /// is OK.
    #[test]
    fn budget_cut_tick_warns_solver_behind() {
        let timing = |advanced: f64| {
            let tick = TickOutput {
                tick: 40,
                state: simulation_state::PLAYING,
                substeps: 5,
                step_wall: 0.025,
                requested_seconds: 1.0 / 30.0,
                advanced_seconds: advanced,
                budget_seconds: 0.025,
                achieved_rtf: 0.31,
                achieved_rate_hz: 30.0,
                short_ticks: 39,
                ..TickOutput::default()
            };
            let a = build_for(&tick, &RecorderState::Disabled);
            a.status[1].clone()
        };
        let s = timing(0.01);
        assert_eq!(s.name, "otm_sim: timing");
        assert_eq!(s.level, diagnostic_level::WARN);
        assert!(
            s.message
                .starts_with("solver behind: real-time factor 0.310 of 1.000; steps of 5.0 ms"),
            "{}",
            s.message
        );
        let value = |k: &str| s.values.iter().find(|v| v.key == k).unwrap().value.clone();
        assert_eq!(value("short ticks"), "39");
        assert_eq!(value("real-time factor achieved [1]"), "3.100000e-1");
        assert_eq!(value("tick rate achieved [Hz]"), "3.000000e1");
        let ok = timing(1.0 / 30.0);
        assert_eq!(ok.level, diagnostic_level::OK, "{}", ok.message);
    }

    /// The mass ledger is on the solver status (`mass injected [kg]`, `mass removed [kg]`,
    /// `mass decayed [kg]`), and a residual above 1e-12 once turns it ERROR until a reset: the
    /// largest residual since the start (`mass_drift_max`), not the last step's, decides.
    #[test]
    fn the_mass_ledger_is_reported_and_its_residual_is_an_error_above_1e_12() {
        let solver_status = |drift: f64, drift_max: f64| {
            let tick = TickOutput {
                tick: 1,
                summary: StepReport {
                    dt_limit_diffusive: 1e-3,
                    dt_limit_advective: f64::INFINITY,
                    dt_limit_displacement: 5e-3,
                    total_mass: 0.75,
                    mass_injected: 0.5,
                    mass_removed: 0.125,
                    mass_decayed: 0.625,
                    mass_drift: drift,
                    mass_drift_max: drift_max,
                    dimension: 3,
                    ..StepReport::default()
                },
                state: simulation_state::PLAYING,
                ..TickOutput::default()
            };
            build_for(&tick, &RecorderState::Disabled).status[0].clone()
        };
        let ok = solver_status(1e-16, 1e-16);
        assert_eq!(ok.level, diagnostic_level::OK, "{}", ok.message);
        let value = |k: &str| {
            ok.values
                .iter()
                .find(|v| v.key == k)
                .map(|v| v.value.clone())
        };
        assert_eq!(value("mass injected [kg]"), Some(g(0.5)));
        assert_eq!(value("mass removed [kg]"), Some(g(0.125)));
        assert_eq!(value("mass decayed [kg]"), Some(g(0.625)));
        assert_eq!(value("mass drift [1]"), Some(g(1e-16)));
        assert_eq!(
            solver_status(1e-12, 1e-12).level,
            diagnostic_level::OK,
            "the bound itself is OK"
        );
        for (drift, max) in [(2e-12, 2e-12), (1e-16, 2e-12), (f64::NAN, f64::NAN)] {
            let e = solver_status(drift, max);
            assert_eq!(e.level, diagnostic_level::ERROR, "{drift:e} {max:e}");
            assert!(e.message.contains("exceeds 1e-12"), "{}", e.message);
        }
    }

    /// An under-resolved concave wall turns the solver status WARN and says so.
    #[test]
    fn under_resolution_warns_by_name() {
        let build_with = |under_resolved: bool| {
            let tick = TickOutput {
                tick: 1,
                summary: StepReport {
                    dt_limit_diffusive: 1e-3,
                    dt_limit_advective: f64::INFINITY,
                    dt_limit_displacement: 5e-3,
                    under_resolved,
                    dimension: 3,
                    ..StepReport::default()
                },
                state: simulation_state::PLAYING,
                ..TickOutput::default()
            };
            let a = build_for(&tick, &RecorderState::Failed("x".into()));
            a.status[0].clone()
        };
        let s = build_with(true);
        assert_eq!(s.name, "otm_sim: solver");
        assert_eq!(s.level, diagnostic_level::WARN);
        assert!(s.message.contains("under-resolved"), "{}", s.message);
        let ok = build_with(false);
        assert_eq!(ok.level, diagnostic_level::OK, "{}", ok.message);
        assert!(!ok.message.contains("under-resolved"));
    }

    /// The node's WARNs are counted on /diagnostics with the last one, cut to a bound at a
    /// character boundary.
    #[test]
    fn warnings_are_counted_with_the_last_one() {
        let mut w = Warnings::default();
        w.push("set_parameters: 'kappa' rejected");
        w.push(&"\u{e9}".repeat(Warnings::MAX_LEN));
        assert_eq!(w.count, 2);
        assert!(w.last.len() <= Warnings::MAX_LEN && w.last.starts_with('\u{e9}'));
        let msg = build(&DiagnosticsInput {
            node_name: "otm_sim",
            node_fqn: "/otm_sim",
            tick: None,
            rate_hz: 30.0,
            real_time_factor: 1.0,
            publisher: &PublisherStats::default(),
            services: ServerStats::default(),
            warnings: &w,
            recorder: &RecorderState::Disabled,
            stamp: Time::default(),
        });
        let p = msg
            .status
            .iter()
            .find(|s| s.name == "otm_sim: parameters")
            .expect("parameters status");
        let value = |k: &str| {
            p.values
                .iter()
                .find(|v| v.key == k)
                .map(|v| v.value.clone())
        };
        assert_eq!(value("warnings").as_deref(), Some("2"));
        assert_eq!(value("last warning"), Some(w.last.clone()));
    }
}
