//! One integration-test binary (each binary relinks rustdds): one module per area.

mod accuracy;
mod decay;
mod extremes;
mod headless;
mod hostile;
mod node_bag;
mod params;
mod readme;
mod recorder;
mod replay;
mod robust;
mod ros;
mod ros_delivery;
mod ros_rclpy;
mod scenes;
mod solver;
mod study;
mod support;
