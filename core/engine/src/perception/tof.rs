//! ToF → obstacles.
