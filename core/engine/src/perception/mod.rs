//! perception (being written)
