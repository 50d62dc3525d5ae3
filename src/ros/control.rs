//! Simulator control: the standard `simulation_interfaces` services on the node's private
//! namespace, as Gazebo serves them on `/gzserver/...` (`~/get_simulation_state`,
//! `~/set_simulation_state`, `~/reset_simulation`, `~/step_simulation`), and otm_sim's own
//! `~/load_scene` (`otm_msgs/srv/LoadScene`).
//!
//! Each request is forwarded to the simulation thread; the reply is held until the thread has
//! answered (StepSimulation answers once the steps are done, as its definition asks).

use std::sync::mpsc::{self, Receiver, TryRecvError};

use rustdds::DomainParticipant;

use super::service::{Incoming, RequestToken, Server, ServerStats, ServiceError};
use super::sim::{Command, Physics, Simulation};
use crate::msgs::sim_srv::*;

/// A reply that waits for the simulation thread.
struct Waiting {
    token: RequestToken,
    rx: Receiver<SimResult>,
    /// The success message (LoadScene: what was loaded).
    note: String,
}

/// Builds a new simulation and its physics parameters from a scene path (LoadScene).
pub type LoadFn<'a> = dyn FnMut(&str) -> Result<(Box<dyn Simulation>, Physics), String> + 'a;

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
    /// is gone); `load` builds a new simulation for LoadScene. Returns malformed-request messages.
    pub fn poll(
        &mut self,
        state: u8,
        send: &mut dyn FnMut(Command) -> bool,
        load: &mut LoadFn,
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
                            let cmd: Result<Command, String> = $cmd;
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
                                Err(e) => self.$server.reply(
                                    token,
                                    &ResultResponse {
                                        result: SimResult::err(result_code::OPERATION_FAILED, e),
                                    },
                                ),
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
        forward!(reset, waiting_reset, |_req, tx| Ok(Command::Reset(tx)));
        forward!(step, waiting_step, |req, tx| if req.steps == 0 {
            Err("steps must be at least 1".to_string())
        } else {
            Ok(Command::Step(req.steps, tx))
        });

        // LoadScene has its own response type.
        for _ in 0..MAX_PER_POLL {
            match self.load.take() {
                None => break,
                Some(Incoming::Malformed(m)) => {
                    malformed.push(format!("dropped a malformed request: {m}"))
                }
                Some(Incoming::Request(token, req)) => match load(&req.scene) {
                    Ok((sim, physics)) => {
                        let s = sim.summary();
                        let note = format!(
                            "loaded {}: {} nodes, {} material points",
                            req.scene, s.node_count, s.point_count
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
                    Err(e) => self.load.reply(
                        token,
                        &LoadSceneResponse {
                            success: false,
                            message: e,
                        },
                    ),
                },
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
