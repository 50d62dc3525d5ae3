//! One integration-test binary (each binary relinks rustdds): one module per area.

mod solver;
mod study;
mod support;
