//! One integration-test binary (each binary relinks rustdds): one module per area.

mod accuracy;
mod extremes;
mod headless;
mod recorder;
mod ros;
mod scenes;
mod solver;
mod support;
