//! Simulator control services: the standard `simulation_interfaces` (ROS 2 simulation
//! interfaces 1.x, as Gazebo serves them) that the node implements, and `otm_msgs`'s own
//! (`msg/srv/*.srv`). Field order and types follow the `.srv` files exactly (CDR is positional).
//! An empty request carries rosidl's one-byte `structure_needs_at_least_one_member`.

use serde::{Deserialize, Serialize};

/// `simulation_interfaces/msg/Result` codes (and the service-specific ones above 100).
pub mod result_code {
    /// `FEATURE_UNSUPPORTED`.
    pub const FEATURE_UNSUPPORTED: u8 = 0;
    /// `OK`.
    pub const OK: u8 = 1;
    /// `NOT_FOUND`.
    pub const NOT_FOUND: u8 = 2;
    /// `INCORRECT_STATE`.
    pub const INCORRECT_STATE: u8 = 3;
    /// `OPERATION_FAILED`.
    pub const OPERATION_FAILED: u8 = 4;
    /// `SetSimulationState::ALREADY_IN_TARGET_STATE`.
    pub const ALREADY_IN_TARGET_STATE: u8 = 101;
    /// `SetSimulationState::STATE_TRANSITION_ERROR`.
    pub const STATE_TRANSITION_ERROR: u8 = 102;
    /// `SetSimulationState::INCORRECT_TRANSITION`.
    pub const INCORRECT_TRANSITION: u8 = 103;
}

/// `simulation_interfaces/msg/SimulationState` values.
pub mod simulation_state {
    /// `STOPPED`: paused and reset.
    pub const STOPPED: u8 = 0;
    /// `PLAYING`.
    pub const PLAYING: u8 = 1;
    /// `PAUSED`.
    pub const PAUSED: u8 = 2;
    /// `QUITTING`: the node shuts down.
    pub const QUITTING: u8 = 3;
}

/// `simulation_interfaces/msg/Result`.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct SimResult {
    /// One of [`result_code`].
    pub result: u8,
    /// Details when useful.
    pub error_message: String,
}

impl SimResult {
    /// `OK` with no message.
    pub fn ok() -> Self {
        Self {
            result: result_code::OK,
            error_message: String::new(),
        }
    }
    /// A failure code with a message.
    pub fn err(result: u8, message: impl Into<String>) -> Self {
        Self {
            result,
            error_message: message.into(),
        }
    }
}

/// `simulation_interfaces/msg/SimulationState`.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Default)]
pub struct SimulationState {
    /// One of [`simulation_state`].
    pub state: u8,
}

/// An empty request (rosidl adds one `uint8` member).
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Default)]
pub struct EmptyRequest {
    /// Always 0.
    pub structure_needs_at_least_one_member: u8,
}

/// `simulation_interfaces/srv/GetSimulationState` response.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct GetSimulationStateResponse {
    /// The current state.
    pub state: SimulationState,
    /// Result code.
    pub result: SimResult,
}

/// `simulation_interfaces/srv/SetSimulationState` request.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Default)]
pub struct SetSimulationStateRequest {
    /// The target state.
    pub state: SimulationState,
}

/// A response that is only a `Result` (SetSimulationState, ResetSimulation, StepSimulation).
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct ResultResponse {
    /// Result code.
    pub result: SimResult,
}

/// `simulation_interfaces/srv/ResetSimulation` scope bits.
pub mod reset_scope {
    /// `SCOPE_DEFAULT` (= all).
    pub const DEFAULT: u8 = 0;
    /// `SCOPE_TIME`.
    pub const TIME: u8 = 1;
    /// `SCOPE_STATE`.
    pub const STATE: u8 = 2;
    /// `SCOPE_SPAWNED`.
    pub const SPAWNED: u8 = 4;
    /// `SCOPE_ALL`.
    pub const ALL: u8 = 255;
}

/// `simulation_interfaces/srv/ResetSimulation` request.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Default)]
pub struct ResetSimulationRequest {
    /// Bit field of [`reset_scope`]; the node always resets everything (time and state).
    pub scope: u8,
}

/// `simulation_interfaces/srv/StepSimulation` request.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Default)]
pub struct StepSimulationRequest {
    /// Ticks to simulate while paused (each advances real_time_factor / rate_hz seconds).
    pub steps: u64,
}

/// `otm_msgs/srv/LoadScene` request (`msg/srv/LoadScene.srv`).
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct LoadSceneRequest {
    /// Scene file path (YAML), as on the command line.
    pub scene: String,
}

/// `otm_msgs/srv/LoadScene` response.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct LoadSceneResponse {
    /// Whether the scene was loaded (the old one keeps running otherwise).
    pub success: bool,
    /// Why not, or what was loaded.
    pub message: String,
}

#[cfg(test)]
mod tests {
    /// The Rust field lists match `msg/srv/LoadScene.srv` (the single source of truth).
    #[test]
    fn load_scene_matches_srv_file() {
        let text = include_str!("../../msg/srv/LoadScene.srv");
        let (req, resp) = text
            .split_once("---")
            .expect("a request and a response part");
        let fields = |part: &str| -> Vec<(String, String)> {
            part.lines()
                .map(|l| l.split('#').next().unwrap_or("").trim())
                .filter(|l| !l.is_empty())
                .map(|l| {
                    let mut it = l.split_whitespace();
                    (
                        it.next().unwrap_or("").to_owned(),
                        it.next().unwrap_or("").to_owned(),
                    )
                })
                .collect()
        };
        assert_eq!(fields(req), [("string".into(), "scene".into())]);
        assert_eq!(
            fields(resp),
            [
                ("bool".into(), "success".into()),
                ("string".into(), "message".into())
            ]
        );
    }
}
