//! Tactile skin → contacts.
