//! One integration-test binary (each binary relinks rustdds): one module per area.

mod support;
mod solver;
mod solver_smoke;
