//! `TorqueCommand`: a controller's answer to one `JointState`.

use iceoryx2::prelude::ZeroCopySend;

use crate::text::{check_count, check_version, copy_vectors};
use crate::{JointState, MAX_JOINTS, PROTOCOL_VERSION, ProtocolError};

/// Joint torques a controller commands in answer to the [`JointState`] with the same `seq`.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("trocar::TorqueCommand")]
pub struct TorqueCommand {
    /// Must equal [`PROTOCOL_VERSION`].
    pub version: u32,
    /// Number of joints used, `<= MAX_JOINTS`; the plant rejects any other count than its own.
    pub n: u32,
    /// `seq` of the [`JointState`] this command answers.
    pub seq: u64,
    /// `CLOCK_MONOTONIC` when the command was published, ns.
    pub t_ns: u64,
    /// Bit set of `TorqueCommand::FLAG_*`.
    pub flags: u32,
    /// Zero; keeps `tau` 8-byte aligned.
    pub reserved: u32,
    /// Total actuator torque per joint, gravity compensation included, N·m (N).
    pub tau: [f64; MAX_JOINTS],
}

impl TorqueCommand {
    /// Asks a faulted plant to recover (see `docs/protocol.md`); `tau` of this command is
    /// not applied.
    pub const FLAG_RECOVER: u32 = 1 << 0;

    /// An all-zero command with `version = PROTOCOL_VERSION` and `n = 0`.
    pub const fn zeroed() -> Self {
        Self {
            version: PROTOCOL_VERSION,
            n: 0,
            seq: 0,
            t_ns: 0,
            flags: 0,
            reserved: 0,
            tau: [0.0; MAX_JOINTS],
        }
    }

    /// A command answering step `seq`, sent at `t_ns` (ns), with torques `tau` (N·m, dim `<= MAX_JOINTS`).
    pub fn new(seq: u64, t_ns: u64, tau: &[f64]) -> Result<Self, ProtocolError> {
        let mut c = Self::zeroed();
        c.seq = seq;
        c.t_ns = t_ns;
        c.set_tau(tau)?;
        Ok(c)
    }

    /// A command answering `state` (same `seq`), sent at `t_ns` (ns), with torques `tau` (N·m).
    pub fn answering(state: &JointState, t_ns: u64, tau: &[f64]) -> Result<Self, ProtocolError> {
        Self::new(state.seq, t_ns, tau)
    }

    /// Overwrites `n` and `tau` in place (unused entries zeroed); no allocation.
    pub fn set_tau(&mut self, tau: &[f64]) -> Result<(), ProtocolError> {
        self.n = copy_vectors(&mut [&mut self.tau], &[("tau", tau)])?;
        Ok(())
    }

    /// Checks `version` and `n` and returns `n`.
    pub fn check(&self) -> Result<usize, ProtocolError> {
        check_version("TorqueCommand", self.version)?;
        check_count("TorqueCommand.n", self.n, MAX_JOINTS)
    }

    /// Used torques (dim `n`), N·m; fails on a bad version or `n`.
    pub fn tau(&self) -> Result<&[f64], ProtocolError> {
        Ok(&self.tau[..self.check()?])
    }

    /// True when every bit of `flag` is set in `flags`.
    pub const fn has(&self, flag: u32) -> bool {
        self.flags & flag == flag
    }
}

impl Default for TorqueCommand {
    fn default() -> Self {
        Self::zeroed()
    }
}
