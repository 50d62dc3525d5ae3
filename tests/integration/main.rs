//! One integration-test binary (each binary relinks rustdds): one module per area.

mod accuracy;
mod headless;
mod recorder;
mod replay;
mod ros;
mod solver;
mod support;
