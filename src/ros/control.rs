//! Simulator control: the standard `simulation_interfaces` services on the node's private
//! namespace, as Gazebo serves them on `/gzserver/...` (`~/get_simulation_state`,
//! `~/set_simulation_state`, `~/reset_simulation`, `~/step_simulation`), and otm_sim's own
//! `~/load_scene` (`otm_msgs/srv/LoadScene`).
//!
//! Each request is forwarded to the simulation thread; the reply is held until the thread has
//! answered (StepSimulation answers once the steps are done, as its definition asks; the thread
//! takes other commands between its ticks, see [`super::tick_loop`]).
//!
//! LoadScene reads and builds the new scene in the background ([`SceneLoads`]): the services,
//! the parameters and SIGINT are served meanwhile. One load at a time: a second request while
//! one runs is answered at once (`success: false`, naming the scene being loaded).
//!
//! ResetSimulation resets time and state together: only `SCOPE_DEFAULT` and `SCOPE_ALL` are
//! supported; any other scope answers `FEATURE_UNSUPPORTED` and resets nothing.

use std::sync::mpsc::{self, Receiver, TryRecvError};

use rustdds::DomainParticipant;

use super::service::{Incoming, RequestToken, Server, ServerStats, ServiceError};
use super::tick_loop::{Command, Physics, Simulation};
use crate::msgs::sim_srv::*;

/// A reply that waits for the simulation thread.
struct Waiting {
    token: RequestToken,
    rx: Receiver<SimResult>,
    /// The success message (LoadScene: what was loaded).
    note: String,
}

/// A finished scene load: the new simulation and its physics parameters, or why it failed.
pub type LoadOutcome = Result<(Box<dyn Simulation>, Physics), String>;

/// The node's side of LoadScene: loads run in the background, one at a time.
pub trait SceneLoads {
    /// Starts loading the scene at `path` in the background; `Err`: refused at once (the
    /// message is the reply).
    fn start(&mut self, path: &str) -> Result<(), String>;
    /// The load started last, once it has finished: the new simulation with its physics
    /// parameters (already applied to the node's parameters), or why it failed. `None`: still
    /// loading.
    fn finished(&mut self) -> Option<LoadOutcome>;
}

/// The control servers.
pub struct ControlServices {
    get_state: Server<EmptyRequest, GetSimulationStateResponse>,
    set_state: Server<SetSimulationStateRequest, ResultResponse>,
    reset: Server<ResetSimulationRequest, ResultResponse>,
    step: Server<StepSimulationRequest, ResultResponse>,
    load: Server<LoadSceneRequest, LoadSceneResponse>,
    waiting_set: Vec<Waiting>,
    waiting_reset: Vec<Waiting>,
    waiting_step: Vec<Waiting>,
    waiting_load: Vec<Waiting>,
    /// The LoadScene request whose scene is being loaded, and its path.
    loading: Option<(RequestToken, String)>,
}

const MAX_PER_POLL: usize = 64;

impl ControlServices {
    /// Creates the servers under `node_fqn`.
    pub fn new(
        participant: &DomainParticipant,
        publisher: &rustdds::Publisher,
        node: &mut ros2_client::Node,
        node_fqn: &str,
    ) -> Result<Self, ServiceError> {
        let name = |s: &str| format!("{node_fqn}/{s}");
        let si = "simulation_interfaces";
        Ok(Self {
            get_state: Server::new(
                participant,
                publisher,
                node,
                &name("get_simulation_state"),
                si,
                "GetSimulationState",
            )?,
            set_state: Server::new(
                participant,
                publisher,
                node,
                &name("set_simulation_state"),
                si,
                "SetSimulationState",
            )?,
            reset: Server::new(
                participant,
                publisher,
                node,
                &name("reset_simulation"),
                si,
                "ResetSimulation",
            )?,
            step: Server::new(
                participant,
                publisher,
                node,
                &name("step_simulation"),
                si,
                "StepSimulation",
            )?,
            load: Server::new(
                participant,
                publisher,
                node,
                &name("load_scene"),
                "otm_msgs",
                "LoadScene",
            )?,
            waiting_set: Vec::new(),
            waiting_reset: Vec::new(),
            waiting_step: Vec::new(),
            waiting_load: Vec::new(),
            loading: None,
        })
    }

    /// Counters summed over the servers.
    pub fn stats(&self) -> ServerStats {
        [
            self.get_state.stats(),
            self.set_state.stats(),
            self.reset.stats(),
            self.step.stats(),
            self.load.stats(),
        ]
        .iter()
        .fold(ServerStats::default(), |a, s| ServerStats {
            answered: a.answered + s.answered,
            malformed: a.malformed + s.malformed,
            unmatched_replies: a.unmatched_replies + s.unmatched_replies,
        })
    }

    /// Takes requests, forwards them, and answers what the simulation thread has finished.
    /// `state` is the current simulation state; `send` forwards a command (false if the thread
    /// is gone); `loads` loads scenes for LoadScene. Returns malformed-request messages.
    pub fn poll(
        &mut self,
        state: u8,
        send: &mut dyn FnMut(Command) -> bool,
        loads: &mut dyn SceneLoads,
    ) -> Vec<String> {
        let mut malformed = Vec::new();
        for _ in 0..MAX_PER_POLL {
            match self.get_state.take() {
                None => break,
                Some(Incoming::Malformed(m)) => {
                    malformed.push(format!("dropped a malformed request: {m}"))
                }
                Some(Incoming::Request(token, _)) => self.get_state.reply(
                    token,
                    &GetSimulationStateResponse {
                        state: SimulationState { state },
                        result: SimResult::ok(),
                    },
                ),
            }
        }
        self.get_state.flush();

        macro_rules! forward {
            ($server:ident, $waiting:ident, |$req:ident, $tx:ident| $cmd:expr) => {
                for _ in 0..MAX_PER_POLL {
                    match self.$server.take() {
                        None => break,
                        Some(Incoming::Malformed(m)) => {
                            malformed.push(format!("dropped a malformed request: {m}"))
                        }
                        Some(Incoming::Request(token, $req)) => {
                            let ($tx, rx) = mpsc::channel();
                            let cmd: Result<Command, SimResult> = $cmd;
                            match cmd.map(|c| send(c)) {
                                Ok(true) => self.$waiting.push(Waiting {
                                    token,
                                    rx,
                                    note: String::new(),
                                }),
                                Ok(false) => self.$server.reply(
                                    token,
                                    &ResultResponse {
                                        result: SimResult::err(
                                            result_code::OPERATION_FAILED,
                                            "the simulation thread has stopped",
                                        ),
                                    },
                                ),
                                Err(result) => {
                                    self.$server.reply(token, &ResultResponse { result })
                                }
                            }
                        }
                    }
                }
                let mut still = Vec::new();
                for w in std::mem::take(&mut self.$waiting) {
                    match w.rx.try_recv() {
                        Ok(result) => self.$server.reply(w.token, &ResultResponse { result }),
                        Err(TryRecvError::Empty) => still.push(w),
                        Err(TryRecvError::Disconnected) => self.$server.reply(
                            w.token,
                            &ResultResponse {
                                result: SimResult::err(
                                    result_code::OPERATION_FAILED,
                                    "the simulation thread has stopped",
                                ),
                            },
                        ),
                    }
                }
                self.$waiting = still;
                self.$server.flush();
            };
        }
        forward!(set_state, waiting_set, |req, tx| Ok(Command::SetState(
            req.state.state,
            tx
        )));
        forward!(reset, waiting_reset, |req, tx| match req.scope {
            reset_scope::DEFAULT | reset_scope::ALL => Ok(Command::Reset(tx)),
            s => Err(SimResult::err(
                result_code::FEATURE_UNSUPPORTED,
                format!(
                    "reset scope {s} is not supported: the node resets time and state together \
                     (SCOPE_DEFAULT 0 or SCOPE_ALL 255); nothing was reset"
                ),
            )),
        });
        forward!(step, waiting_step, |req, tx| {
            let max = super::tick_loop::MAX_STEP_TICKS;
            if req.steps == 0 || req.steps > max {
                Err(SimResult::err(
                    result_code::OPERATION_FAILED,
                    format!("steps must be in [1, {max}], got {}", req.steps),
                ))
            } else {
                Ok(Command::Step(req.steps, tx))
            }
        });

        // LoadScene has its own response type.
        for _ in 0..MAX_PER_POLL {
            match self.load.take() {
                None => break,
                Some(Incoming::Malformed(m)) => {
                    malformed.push(format!("dropped a malformed request: {m}"))
                }
                Some(Incoming::Request(token, req)) => {
                    if let Some((_, busy)) = &self.loading {
                        let message = format!(
                            "another scene is being loaded ({}); try again once it is answered",
                            crate::config::scene_file::shorten(busy)
                        );
                        self.load.reply(
                            token,
                            &LoadSceneResponse {
                                success: false,
                                message,
                            },
                        );
                        continue;
                    }
                    match loads.start(&req.scene) {
                        Ok(()) => self.loading = Some((token, req.scene)),
                        Err(message) => self.load.reply(
                            token,
                            &LoadSceneResponse {
                                success: false,
                                message,
                            },
                        ),
                    }
                }
            }
        }
        if self.loading.is_some()
            && let Some(result) = loads.finished()
            && let Some((token, scene)) = self.loading.take()
        {
            match result {
                Ok((sim, physics)) => {
                    let s = sim.summary();
                    let note = format!(
                        "loaded {scene}: {} nodes, {} material points",
                        s.node_count, s.point_count
                    );
                    let (tx, rx) = mpsc::channel();
                    if send(Command::Replace(sim, physics, tx)) {
                        self.waiting_load.push(Waiting { token, rx, note });
                    } else {
                        self.load.reply(
                            token,
                            &LoadSceneResponse {
                                success: false,
                                message: "the simulation thread has stopped".into(),
                            },
                        );
                    }
                }
                Err(message) => self.load.reply(
                    token,
                    &LoadSceneResponse {
                        success: false,
                        message,
                    },
                ),
            }
        }
        let mut still = Vec::new();
        for w in std::mem::take(&mut self.waiting_load) {
            match w.rx.try_recv() {
                Ok(r) => self.load.reply(
                    w.token,
                    &LoadSceneResponse {
                        success: r.result == result_code::OK,
                        message: if r.result == result_code::OK {
                            w.note
                        } else {
                            r.error_message
                        },
                    },
                ),
                Err(TryRecvError::Empty) => still.push(w),
                Err(TryRecvError::Disconnected) => self.load.reply(
                    w.token,
                    &LoadSceneResponse {
                        success: false,
                        message: "the simulation thread has stopped".into(),
                    },
                ),
            }
        }
        self.waiting_load = still;
        self.load.flush();
        malformed
    }
}
