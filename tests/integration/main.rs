//! One integration-test binary (each binary relinks rustdds): one module per area.

mod accuracy;
mod recorder;
mod solver;
mod support;
