//! What the headless runner records: the node's topics, built from the solver's state the same way
//! (the cloud by the node's own [`crate::ros::messages::points_cloud_subset`]), so studies and CI read results through the
//! format users replay.

use crate::msgs::{
    Clock, DiagnosticArray, DiagnosticStatus, Header, KeyValue, PointCloud2, SolverStatus, Time,
    diagnostic_level,
};
use crate::recorder::{BagConfig, QosProfile, Recorder, Stamps, Topic};
use crate::solver::{AnySolver, StepReport};

/// Topic names of a node named `otm_sim` in the root namespace.
pub const POINTS_TOPIC: &str = "/otm_sim/material_points";
/// See [`POINTS_TOPIC`].
pub const STATUS_TOPIC: &str = "/otm_sim/status";

/// The solver's diagnostic status (`otm_sim: solver`) of a step report: OK, or WARN with the
/// reason (under-resolution, rejected steps, shape-function fallbacks).
pub fn solver_diagnostic(r: &StepReport, hardware_id: &str) -> DiagnosticStatus {
    let mut reasons = Vec::new();
    if r.under_resolved {
        reasons.push("concave wall under-resolved (eqs. 47-48)".to_owned());
    }
    if r.rejected_steps > 0 {
        reasons.push(format!(
            "{} steps rejected and retried smaller",
            r.rejected_steps
        ));
    }
    if r.newton_fallbacks > 0 {
        reasons.push(format!("{} shape-function fallbacks", r.newton_fallbacks));
    }
    let kv = |k: &str, v: String| KeyValue {
        key: k.to_owned(),
        value: v,
    };
    DiagnosticStatus {
        level: if reasons.is_empty() {
            diagnostic_level::OK
        } else {
            diagnostic_level::WARN
        },
        name: "otm_sim: solver".to_owned(),
        message: if reasons.is_empty() {
            "running".to_owned()
        } else {
            reasons.join("; ")
        },
        hardware_id: hardware_id.to_owned(),
        values: vec![
            kv("sim time [s]", format!("{}", r.time)),
            kv("step", r.step.to_string()),
            kv("dt [s]", format!("{:e}", r.dt)),
            kv(
                "dt limit diffusive [s]",
                format!("{:e}", r.dt_limit_diffusive),
            ),
            kv(
                "dt limit displacement [s]",
                format!("{:e}", r.dt_limit_displacement),
            ),
            kv(
                "dt limit advective [s]",
                format!("{:e}", r.dt_limit_advective),
            ),
            kv("kappa [m^2/s]", format!("{}", r.kappa)),
            kv("material points", r.point_count.to_string()),
            kv("nodes", r.node_count.to_string()),
            kv("total mass [kg]", format!("{:e}", r.total_mass)),
            kv("mass injected [kg]", format!("{:e}", r.mass_injected)),
            kv("mass removed [kg]", format!("{:e}", r.mass_removed)),
            kv("mass decayed [kg]", format!("{:e}", r.mass_decayed)),
            kv("mass drift", format!("{:e}", r.mass_drift)),
            kv("mean density [kg/m^D]", format!("{:e}", r.mean_density)),
            kv("occupied volume [m^D]", format!("{:e}", r.occupied_volume)),
            kv("max node radius [m]", format!("{}", r.max_node_radius)),
            kv("min det F", format!("{}", r.min_det_f)),
            kv("rejected steps", r.rejected_steps.to_string()),
            kv("shape-function fallbacks", r.newton_fallbacks.to_string()),
        ],
    }
}

/// When a bag is split into its next file (`<name>_1.mcap`, ...), as `ros2 bag record`'s
/// `--max-bag-size` and `--max-bag-duration`; 0 = never.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BagLimits {
    /// Bytes of a file \[bytes\].
    pub max_bag_size: u64,
    /// Seconds of log time in a file \[s\].
    pub max_bag_duration: u64,
}

impl BagLimits {
    /// The recorder's configuration for `dir` with these limits.
    pub fn apply(self, config: BagConfig) -> BagConfig {
        config
            .max_file_size((self.max_bag_size > 0).then_some(self.max_bag_size))
            .max_file_duration(
                (self.max_bag_duration > 0)
                    .then(|| std::time::Duration::from_secs(self.max_bag_duration)),
            )
    }
}

/// A bag written by the headless runner.
pub struct HeadlessBag {
    recorder: Recorder,
    points: Topic<PointCloud2>,
    status: Topic<SolverStatus>,
    clock: Topic<Clock>,
    diagnostics: Topic<DiagnosticArray>,
    epoch: u64,
    accuracy: String,
    /// `publish.density_smoothed` (its neighbours; `None`: off).
    density_smoothed: Option<usize>,
}

impl HeadlessBag {
    /// Opens the bag directory (as `ros2 bag record -o DIR`). `density_smoothed`: the
    /// neighbours of the cloud's `density_smoothed` field, `None` for none
    /// ([`crate::ros::messages::density_smoothed`] of the run's parameters); `limits`: when to
    /// split.
    pub fn open(
        dir: &std::path::Path,
        accuracy: &str,
        density_smoothed: Option<usize>,
        limits: BagLimits,
    ) -> anyhow::Result<Self> {
        let recorder = Recorder::start(limits.apply(BagConfig::new(dir)));
        if let crate::recorder::RecorderState::Failed(reason) = recorder.status().state {
            anyhow::bail!("cannot record to {}: {reason}", dir.display());
        }
        Ok(Self {
            points: recorder.add_topic(POINTS_TOPIC, QosProfile::reliable(1)),
            status: recorder.add_topic(STATUS_TOPIC, QosProfile::reliable(10)),
            clock: recorder.add_topic("/clock", QosProfile::best_effort(1)),
            diagnostics: recorder.add_topic("/diagnostics", QosProfile::reliable(10)),
            recorder,
            epoch: Stamps::wall_now(),
            accuracy: accuracy.to_owned(),
            density_smoothed,
        })
    }

    /// Records the current state (clock, status, diagnostics, material points). `Err` when the
    /// cloud cannot be built (see [`crate::ros::messages::points_cloud`]).
    pub fn snapshot(&self, solver: &AnySolver, wall_seconds: f64) -> anyhow::Result<()> {
        let r = solver.report();
        let stamps = Stamps::simulated_at(self.epoch, r.time);
        let stamp = Time::from_seconds(r.time);
        self.recorder
            .record(&self.clock, &Clock { clock: stamp }, stamps);
        // One step per snapshot, no ticks: the tick rates stay 0.
        let status = SolverStatus {
            substeps: 1,
            step_wall_time: wall_seconds,
            ..crate::ros::messages::solver_status(r, "world", &self.accuracy)
        };
        self.recorder.record(&self.status, &status, stamps);
        let diag = DiagnosticArray {
            header: Header {
                stamp,
                frame_id: String::new(),
            },
            status: vec![solver_diagnostic(r, "otm_sim")],
        };
        self.recorder.record(&self.diagnostics, &diag, stamps);
        let cloud = crate::ros::messages::points_cloud_subset(
            &solver.snapshot(),
            "world",
            1,
            self.density_smoothed,
        )
        .map_err(|e| anyhow::anyhow!("{POINTS_TOPIC} at t = {} s: {e}", r.time))?;
        self.recorder.record(&self.points, &cloud, stamps);
        Ok(())
    }

    /// Why the recorder failed (a full disk, an I/O error), if it did.
    pub fn failure(&self) -> Option<String> {
        match self.recorder.status().state {
            crate::recorder::RecorderState::Failed(reason) => Some(reason),
            _ => None,
        }
    }

    /// Completes the MCAP and writes metadata.yaml.
    pub fn finish(self) -> anyhow::Result<()> {
        self.recorder.finish()?;
        Ok(())
    }
}
