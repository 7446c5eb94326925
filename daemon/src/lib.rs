//! trocard, the real-time virtual-mechanism control daemon.
//!
//! The RT loop (read newest state → controller tick → safety stage → publish) and the
//! non-RT side (commands, validation, preparing and retiring controllers) are separate
//! modules; everything the RT thread touches is preallocated.

pub mod handover;
pub mod rt;
pub mod safety;
