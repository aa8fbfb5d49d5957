//! robot (being written)
