//! One integration-test binary (each binary relinks rustdds): one module per area.

mod scenes;
mod solver;
mod support;
