//! Riccati equations (CARE/DARE) and LQR gains (being written).
