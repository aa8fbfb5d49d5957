//! compose (being written)
