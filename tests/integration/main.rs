//! One integration-test binary (each binary relinks rustdds): one module per area.

mod accuracy;
mod recorder;
mod ros;
mod solver;
mod support;
