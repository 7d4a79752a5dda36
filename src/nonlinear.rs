//! Nonlinear Newton–Euler quadcopter model (being written).
