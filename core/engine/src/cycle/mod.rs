//! cycle (being written)
