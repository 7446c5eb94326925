//! Service names, all built under one configurable prefix.

use iceoryx2::prelude::ServiceName;

use crate::NameError;

/// Longest accepted prefix, bytes (leaves room for the suffixes within iceoryx2's 255).
pub const MAX_PREFIX_LEN: usize = 200;

/// Checks a prefix: 1..=[`MAX_PREFIX_LEN`] bytes of `A-Z a-z 0-9 _ - . /`, where `/`
/// separates non-empty segments that are not `.` or `..`.
pub fn validate_prefix(prefix: &str) -> Result<(), NameError> {
    if prefix.is_empty() {
        return Err(NameError::Empty);
    }
    if prefix.len() > MAX_PREFIX_LEN {
        return Err(NameError::TooLong {
            prefix: prefix.to_owned(),
            len: prefix.len(),
            max: MAX_PREFIX_LEN,
        });
    }
    if let Some((at, ch)) = prefix
        .char_indices()
        .find(|&(_, c)| !(c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.' | '/')))
    {
        return Err(NameError::Character {
            prefix: prefix.to_owned(),
            ch,
            at,
        });
    }
    if prefix
        .split('/')
        .any(|seg| seg.is_empty() || seg == "." || seg == "..")
    {
        return Err(NameError::Segment {
            prefix: prefix.to_owned(),
        });
    }
    Ok(())
}

/// The names of every trocar service under one prefix: `<prefix>/<suffix>`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    prefix: String,
    joint_state: ServiceName,
    joint_state_ready: ServiceName,
    torque: ServiceName,
    torque_ready: ServiceName,
    telemetry: ServiceName,
    events: ServiceName,
    command: ServiceName,
    status: ServiceName,
}

impl ServiceNames {
    /// Prefix used when none is configured.
    pub const DEFAULT_PREFIX: &'static str = "trocar";
    /// Suffix of the pub-sub service carrying [`crate::JointState`].
    pub const JOINT_STATE: &'static str = "joint_state";
    /// Suffix of the event service the plant notifies after each `JointState`.
    pub const JOINT_STATE_READY: &'static str = "joint_state_ready";
    /// Suffix of the pub-sub service carrying [`crate::TorqueCommand`].
    pub const TORQUE: &'static str = "torque";
    /// Suffix of the event service a controller notifies after each `TorqueCommand`.
    pub const TORQUE_READY: &'static str = "torque_ready";
    /// Suffix of the pub-sub service carrying [`crate::Telemetry`].
    pub const TELEMETRY: &'static str = "telemetry";
    /// Suffix of the pub-sub service carrying [`crate::Event`].
    pub const EVENTS: &'static str = "events";
    /// Suffix of the request-response service [`crate::CommandRequest`] -> [`crate::CommandResponse`].
    pub const COMMAND: &'static str = "command";
    /// Suffix of the pub-sub service carrying [`crate::Status`].
    pub const STATUS: &'static str = "status";

    /// Builds and validates all names under `prefix` (see [`validate_prefix`]).
    pub fn new(prefix: &str) -> Result<Self, NameError> {
        validate_prefix(prefix)?;
        let make = |suffix: &str| {
            let name = format!("{prefix}/{suffix}");
            ServiceName::new(&name).map_err(|e| NameError::Iceoryx {
                reason: e.to_string(),
                name,
            })
        };
        Ok(Self {
            prefix: prefix.to_owned(),
            joint_state: make(Self::JOINT_STATE)?,
            joint_state_ready: make(Self::JOINT_STATE_READY)?,
            torque: make(Self::TORQUE)?,
            torque_ready: make(Self::TORQUE_READY)?,
            telemetry: make(Self::TELEMETRY)?,
            events: make(Self::EVENTS)?,
            command: make(Self::COMMAND)?,
            status: make(Self::STATUS)?,
        })
    }

    /// The prefix all names were built under.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// `<prefix>/joint_state` (pub-sub, `JointState`).
    pub fn joint_state(&self) -> &ServiceName {
        &self.joint_state
    }

    /// `<prefix>/joint_state_ready` (event, notified after each `JointState`).
    pub fn joint_state_ready(&self) -> &ServiceName {
        &self.joint_state_ready
    }

    /// `<prefix>/torque` (pub-sub, `TorqueCommand`).
    pub fn torque(&self) -> &ServiceName {
        &self.torque
    }

    /// `<prefix>/torque_ready` (event, notified after each `TorqueCommand`).
    pub fn torque_ready(&self) -> &ServiceName {
        &self.torque_ready
    }

    /// `<prefix>/telemetry` (pub-sub, `Telemetry`).
    pub fn telemetry(&self) -> &ServiceName {
        &self.telemetry
    }

    /// `<prefix>/events` (pub-sub, `Event`).
    pub fn events(&self) -> &ServiceName {
        &self.events
    }

    /// `<prefix>/command` (request-response, `CommandRequest` -> `CommandResponse`).
    pub fn command(&self) -> &ServiceName {
        &self.command
    }

    /// `<prefix>/status` (pub-sub, `Status`).
    pub fn status(&self) -> &ServiceName {
        &self.status
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn good_prefixes_compose_names() -> Result<(), NameError> {
        let n = ServiceNames::new("trocar")?;
        assert_eq!(n.joint_state().as_str(), "trocar/joint_state");
        assert_eq!(n.torque().as_str(), "trocar/torque");
        assert_eq!(n.telemetry().as_str(), "trocar/telemetry");
        assert_eq!(n.events().as_str(), "trocar/events");
        assert_eq!(n.command().as_str(), "trocar/command");
        assert_eq!(n.status().as_str(), "trocar/status");
        assert_eq!(n.joint_state_ready().as_str(), "trocar/joint_state_ready");
        assert_eq!(n.torque_ready().as_str(), "trocar/torque_ready");
        let n = ServiceNames::new("test/1234/lock-step_v1.2")?;
        assert_eq!(n.prefix(), "test/1234/lock-step_v1.2");
        Ok(())
    }

    #[test]
    fn bad_prefixes_are_rejected_with_the_reason() {
        assert_eq!(validate_prefix(""), Err(NameError::Empty));
        for bad in ["/abs", "trail/", "a//b", "a/./b", "..", "a/../b"] {
            assert!(
                matches!(validate_prefix(bad), Err(NameError::Segment { .. })),
                "{bad}"
            );
        }
        assert!(matches!(
            validate_prefix("a b"),
            Err(NameError::Character { ch: ' ', at: 1, .. })
        ));
        assert!(matches!(
            validate_prefix("iox2://x"),
            Err(NameError::Character { ch: ':', .. })
        ));
        assert!(matches!(
            validate_prefix("ü"),
            Err(NameError::Character {
                ch: 'ü', at: 0, ..
            })
        ));
        let long = "a".repeat(MAX_PREFIX_LEN + 1);
        assert!(matches!(
            validate_prefix(&long),
            Err(NameError::TooLong { .. })
        ));
        assert!(ServiceNames::new(&"a".repeat(MAX_PREFIX_LEN)).is_ok());
    }
}
