//! Sensor simulators: each turns a [`crate::scene::Scene`] into what the real sensor would record.

pub mod camera;
pub mod lidar;
