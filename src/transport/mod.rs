//! Transports (features `zenoh`, `ros2`).
