//! The node's parameters are the parameter model of both runners, [`crate::config::model`]:
//! declarations in [`crate::config::model::table`], checks in [`crate::config::model::spec`],
//! the store in [`crate::config::model::store`]. Re-exported here for the node's modules.

pub use crate::config::model::table::declarations as otm_sim_specs;
pub use crate::config::model::{
    Change, ParamSpec, ParamStore, ParamType, Range, set_solver_initial, solver_settings,
    solver_values,
};
