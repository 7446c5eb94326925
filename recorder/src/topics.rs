//! The recorded topics: one MCAP channel per trocar service, plus the recorder's own.

use crate::RecorderError;

/// A recorded trocar service.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Topic {
    /// `<prefix>/joint_state` (`JointState`, plant → controller).
    JointState,
    /// `<prefix>/torque` (`TorqueCommand`, controller → plant).
    Torque,
    /// `<prefix>/telemetry` (`Telemetry`, daemon, one per tick).
    Telemetry,
    /// `<prefix>/events` (`Event`, several publishers).
    Events,
    /// `<prefix>/status` (`Status`, daemon's latest state).
    Status,
}

impl Topic {
    /// Every topic, in channel order.
    pub const ALL: [Topic; 5] = [
        Topic::JointState,
        Topic::Torque,
        Topic::Telemetry,
        Topic::Events,
        Topic::Status,
    ];

    /// Short name as given on the command line (`joint_state`, …).
    pub const fn name(self) -> &'static str {
        match self {
            Topic::JointState => "joint_state",
            Topic::Torque => "torque",
            Topic::Telemetry => "telemetry",
            Topic::Events => "events",
            Topic::Status => "status",
        }
    }

    /// MCAP channel topic (`/joint_state`, …).
    pub const fn channel(self) -> &'static str {
        match self {
            Topic::JointState => "/joint_state",
            Topic::Torque => "/torque",
            Topic::Telemetry => "/telemetry",
            Topic::Events => "/events",
            Topic::Status => "/status",
        }
    }

    /// Index in [`Topic::ALL`].
    pub const fn index(self) -> usize {
        self as usize
    }

    /// Whether the sample counter of this topic is a per-publisher sequence (gaps are counted).
    /// `status` is published at a low rate with the controller tick, so it has none.
    pub const fn has_sequence(self) -> bool {
        !matches!(self, Topic::Status)
    }

    /// Parses a short name or a channel name (`telemetry` or `/telemetry`).
    pub fn parse(name: &str) -> Result<Topic, RecorderError> {
        let n = name.trim().trim_start_matches('/');
        Topic::ALL
            .into_iter()
            .find(|t| t.name() == n)
            .ok_or_else(|| RecorderError::UnknownTopic {
                name: name.to_owned(),
                known: Topic::ALL.map(Topic::name).join(", "),
            })
    }

    /// Topic of an MCAP channel name, if it is one of the recorded services.
    pub fn from_channel(channel: &str) -> Option<Topic> {
        Topic::ALL.into_iter().find(|t| t.channel() == channel)
    }
}

/// MCAP channel of the gap reports written by the recorder itself.
pub const GAPS_CHANNEL: &str = "/recorder/gaps";

/// A set of topics to record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TopicSet([bool; 5]);

impl TopicSet {
    /// Every topic.
    pub const fn all() -> Self {
        TopicSet([true; 5])
    }

    /// No topic.
    pub const fn none() -> Self {
        TopicSet([false; 5])
    }

    /// Adds `t`.
    #[must_use]
    pub const fn with(mut self, t: Topic) -> Self {
        self.0[t.index()] = true;
        self
    }

    /// Whether `t` is in the set.
    pub const fn contains(&self, t: Topic) -> bool {
        self.0[t.index()]
    }

    /// Parses names (see [`Topic::parse`]); an empty list means every topic.
    pub fn parse<S: AsRef<str>>(names: &[S]) -> Result<Self, RecorderError> {
        if names.is_empty() {
            return Ok(Self::all());
        }
        let mut set = Self::none();
        for n in names {
            set = set.with(Topic::parse(n.as_ref())?);
        }
        Ok(set)
    }

    /// The topics in the set, in channel order.
    pub fn iter(&self) -> impl Iterator<Item = Topic> + '_ {
        Topic::ALL.into_iter().filter(|t| self.contains(*t))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_unknown_names_are_listed() {
        for t in Topic::ALL {
            assert_eq!(Topic::parse(t.name()).ok(), Some(t));
            assert_eq!(Topic::parse(t.channel()).ok(), Some(t));
            assert_eq!(Topic::from_channel(t.channel()), Some(t));
            assert_eq!(Topic::ALL[t.index()], t);
        }
        let e = Topic::parse("tf").err().map(|e| e.to_string());
        assert!(e.is_some_and(|m| m.contains("\"tf\"") && m.contains("telemetry")));
        let set = TopicSet::parse(&["telemetry", "/events"]).ok();
        assert_eq!(
            set.map(|s| s.iter().collect::<Vec<_>>()),
            Some(vec![Topic::Telemetry, Topic::Events])
        );
        assert_eq!(TopicSet::parse::<&str>(&[]).ok(), Some(TopicSet::all()));
    }
}
