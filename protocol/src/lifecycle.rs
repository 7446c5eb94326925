//! Controller lifecycle states as carried (`u8`) in telemetry, status and responses.

use crate::ProtocolError;

/// Lifecycle of the control daemon's controller (ros2_control style, plus `Faulted`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum LifecycleState {
    /// No mechanism or gains loaded.
    Unconfigured = 0,
    /// Configured, not commanding torques.
    Inactive = 1,
    /// Commanding torques every tick.
    Active = 2,
    /// Stopped by a fault; needs an explicit recovery.
    Faulted = 3,
    /// Shutting down; no further transitions.
    Finalized = 4,
}

impl LifecycleState {
    /// The wire code.
    pub const fn as_u8(self) -> u8 {
        self as u8
    }

    /// Decodes a wire code.
    pub const fn from_u8(code: u8) -> Result<Self, ProtocolError> {
        match code {
            0 => Ok(Self::Unconfigured),
            1 => Ok(Self::Inactive),
            2 => Ok(Self::Active),
            3 => Ok(Self::Faulted),
            4 => Ok(Self::Finalized),
            other => Err(ProtocolError::UnknownCode {
                field: "lifecycle",
                got: other as u32,
            }),
        }
    }

    /// Lower-case name (`"active"`), for logs and tools.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Unconfigured => "unconfigured",
            Self::Inactive => "inactive",
            Self::Active => "active",
            Self::Faulted => "faulted",
            Self::Finalized => "finalized",
        }
    }
}
