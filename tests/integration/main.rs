//! One integration-test binary (each binary relinks rustdds): one module per area.

mod extremes;
mod scenes;
mod solver;
mod support;
