//! [`AnySolver`]: a solver of either dimension behind one type, for the node, the headless runner
//! and the recorder. Positions come out as `[f64; 3]` (z = 0 in 2-D).

use super::{Settings, Solver, SolverError, StepReport, TickReport};

/// A 2-D or 3-D solver.
pub enum AnySolver {
    /// A 2-D scene.
    D2(Box<Solver<2>>),
    /// A 3-D scene.
    D3(Box<Solver<3>>),
}

/// A copy of the state for publishing and recording: one array per field.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Snapshot {
    /// Simulation time \[s\].
    pub time: f64,
    /// MP positions \[m\] (z = 0 in 2-D).
    pub points: Vec<[f64; 3]>,
    /// MP densities [kg/m^D].
    pub densities: Vec<f64>,
    /// MP volumes [m^D].
    pub volumes: Vec<f64>,
    /// MP masses \[kg\].
    pub masses: Vec<f64>,
    /// Node positions \[m\] (z = 0 in 2-D).
    pub nodes: Vec<[f64; 3]>,
}

macro_rules! both {
    ($self:expr, $s:ident => $e:expr) => {
        match $self {
            AnySolver::D2($s) => $e,
            AnySolver::D3($s) => $e,
        }
    };
}

fn to3<const D: usize>(x: &super::Vector<D>) -> [f64; 3] {
    let mut o = [0.0; 3];
    o[..D].copy_from_slice(x.as_slice());
    o
}

impl AnySolver {
    /// 2 or 3.
    pub fn dimension(&self) -> usize {
        match self {
            AnySolver::D2(_) => 2,
            AnySolver::D3(_) => 3,
        }
    }
    /// See [`Solver::advance`].
    pub fn advance(&mut self, duration: f64) -> Result<TickReport, SolverError> {
        both!(self, s => s.advance(duration))
    }
    /// See [`Solver::step`].
    pub fn step(&mut self) -> Result<&StepReport, SolverError> {
        both!(self, s => s.step())
    }
    /// See [`Solver::time`].
    pub fn time(&self) -> f64 {
        both!(self, s => s.time())
    }
    /// See [`Solver::report`].
    pub fn report(&self) -> &StepReport {
        both!(self, s => s.report())
    }
    /// The container's volume [m^D].
    pub fn container_volume(&self) -> f64 {
        both!(self, s => s.container().volume())
    }
    /// See [`Solver::set_report_node_spacing`].
    pub fn set_report_node_spacing(&mut self, on: bool) {
        both!(self, s => s.set_report_node_spacing(on))
    }
    /// See [`Solver::kappa`].
    pub fn kappa(&self) -> f64 {
        both!(self, s => s.kappa())
    }
    /// See [`Solver::set_kappa`].
    pub fn set_kappa(&mut self, kappa: f64) -> Result<(), SolverError> {
        both!(self, s => s.set_kappa(kappa))
    }
    /// See [`Solver::decay_rate`].
    pub fn decay_rate(&self) -> f64 {
        both!(self, s => s.decay_rate())
    }
    /// See [`Solver::set_decay_rate`].
    pub fn set_decay_rate(&mut self, lambda: f64) -> Result<(), SolverError> {
        both!(self, s => s.set_decay_rate(lambda))
    }
    /// See [`Solver::ledger`].
    pub fn ledger(&self) -> &super::ledger::Ledger {
        both!(self, s => s.ledger())
    }
    /// See [`Solver::settings`].
    pub fn settings(&self) -> &Settings {
        both!(self, s => s.settings())
    }
    /// See [`Solver::set_settings`].
    pub fn set_settings(&mut self, settings: Settings) -> Result<(), SolverError> {
        both!(self, s => s.set_settings(settings))
    }
    /// See [`Solver::set_interrupt_handle`].
    pub fn set_interrupt_handle(&mut self, flag: std::sync::Arc<std::sync::atomic::AtomicBool>) {
        both!(self, s => s.set_interrupt_handle(flag))
    }
    /// See [`Solver::reset`].
    pub fn reset(&mut self) {
        both!(self, s => s.reset())
    }
    /// Number of MPs.
    pub fn point_count(&self) -> usize {
        both!(self, s => s.points().len())
    }
    /// A copy of the state.
    pub fn snapshot(&self) -> Snapshot {
        both!(self, s => Snapshot {
            time: s.time(),
            points: s.points().iter().map(to3).collect(),
            densities: s.densities(),
            volumes: s.volumes().to_vec(),
            masses: s.masses().to_vec(),
            nodes: s.nodes().iter().map(to3).collect(),
        })
    }
}

impl AnySolver {
    /// See [`Solver::step_until`].
    pub fn step_until(&mut self, t_max: f64) -> Result<&StepReport, SolverError> {
        both!(self, s => s.step_until(t_max))
    }
}
