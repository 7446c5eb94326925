//! Every iceoryx2 builder call of the recorder, so its communication graph reads in one place.
//!
//! | service (`<prefix>/…`) | pattern | recorder side | queue |
//! |---|---|---|---|
//! | `joint_state` | pub-sub `JointState` | subscriber | 4096 (`qos::JOINT_STATE_MAX_BUFFER`) |
//! | `torque` | pub-sub `TorqueCommand` | subscriber | 4096 (`qos::TORQUE_MAX_BUFFER`) |
//! | `telemetry` | pub-sub `Telemetry` | subscriber | 4096 |
//! | `events` | pub-sub `Event` | subscriber | 4096 |
//! | `status` | pub-sub `Status` | subscriber | 16 |
//!
//! Every service is opened with `open_or_create` and the settings of `trocar_protocol::qos`
//! (safe overflow: a full recorder queue drops its oldest sample; publishers never block).
//! [`SamplePublishers`] is the publishing side of the same services, for tests and demos.

use core::fmt::Display;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use trocar_protocol::{
    Event, JointState, ServiceNames, Status, Telemetry, TorqueCommand, monotonic_ns, qos,
};

use crate::RecorderError;
use crate::topics::{Topic, TopicSet};

fn err<E: Display>(what: &'static str, service: &ServiceName) -> impl FnOnce(E) -> RecorderError {
    move |e| RecorderError::Iceoryx {
        what,
        service: service.as_str().to_owned(),
        reason: e.to_string(),
    }
}

/// Creates a node named `name` with iceoryx2's signal handling disabled.
fn create_node(name: &str) -> Result<Node<ipc::Service>, RecorderError> {
    let fail = |what: &'static str, e: &dyn Display| RecorderError::Iceoryx {
        what,
        service: String::new(),
        reason: e.to_string(),
    };
    let node_name = NodeName::new(name).map_err(|e| fail("node name", &e))?;
    NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| fail("create node", &e))
}

/// Opens (or creates) the pub-sub service of `topic` with the protocol's QoS.
macro_rules! service {
    ($node:expr, $name:expr, $ty:ty, $hist:expr, $buf:expr, $pubs:expr, $subs:expr) => {
        $node
            .service_builder($name)
            .publish_subscribe::<$ty>()
            .history_size($hist)
            .subscriber_max_buffer_size($buf)
            .enable_safe_overflow(qos::SAFE_OVERFLOW)
            .max_publishers($pubs)
            .max_subscribers($subs)
            .max_nodes(qos::MAX_NODES)
            .open_or_create()
            .map_err(err("open or create service", $name))
    };
}

fn joint_state(
    node: &Node<ipc::Service>,
    names: &ServiceNames,
) -> Result<PortFactory<ipc::Service, JointState, ()>, RecorderError> {
    service!(
        node,
        names.joint_state(),
        JointState,
        qos::JOINT_STATE_HISTORY,
        qos::JOINT_STATE_MAX_BUFFER,
        qos::JOINT_STATE_MAX_PUBLISHERS,
        qos::JOINT_STATE_MAX_SUBSCRIBERS
    )
}

fn torque(
    node: &Node<ipc::Service>,
    names: &ServiceNames,
) -> Result<PortFactory<ipc::Service, TorqueCommand, ()>, RecorderError> {
    service!(
        node,
        names.torque(),
        TorqueCommand,
        qos::TORQUE_HISTORY,
        qos::TORQUE_MAX_BUFFER,
        qos::TORQUE_MAX_PUBLISHERS,
        qos::TORQUE_MAX_SUBSCRIBERS
    )
}

fn telemetry(
    node: &Node<ipc::Service>,
    names: &ServiceNames,
) -> Result<PortFactory<ipc::Service, Telemetry, ()>, RecorderError> {
    service!(
        node,
        names.telemetry(),
        Telemetry,
        qos::TELEMETRY_HISTORY,
        qos::TELEMETRY_MAX_BUFFER,
        qos::TELEMETRY_MAX_PUBLISHERS,
        qos::TELEMETRY_MAX_SUBSCRIBERS
    )
}

fn events(
    node: &Node<ipc::Service>,
    names: &ServiceNames,
) -> Result<PortFactory<ipc::Service, Event, ()>, RecorderError> {
    service!(
        node,
        names.events(),
        Event,
        qos::EVENTS_HISTORY,
        qos::EVENTS_MAX_BUFFER,
        qos::EVENTS_MAX_PUBLISHERS,
        qos::EVENTS_MAX_SUBSCRIBERS
    )
}

fn status(
    node: &Node<ipc::Service>,
    names: &ServiceNames,
) -> Result<PortFactory<ipc::Service, Status, ()>, RecorderError> {
    service!(
        node,
        names.status(),
        Status,
        qos::STATUS_HISTORY,
        qos::STATUS_MAX_BUFFER,
        qos::STATUS_MAX_PUBLISHERS,
        qos::STATUS_MAX_SUBSCRIBERS
    )
}

/// One received sample of any recorded service.
// Samples are copied by value into reused batches; boxing the large ones would allocate
// per sample.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sample {
    /// From `joint_state`.
    JointState(JointState),
    /// From `torque`.
    Torque(TorqueCommand),
    /// From `telemetry`.
    Telemetry(Telemetry),
    /// From `events`.
    Event(Event),
    /// From `status`.
    Status(Status),
}

impl Sample {
    /// The topic it came from.
    pub const fn topic(&self) -> Topic {
        match self {
            Sample::JointState(_) => Topic::JointState,
            Sample::Torque(_) => Topic::Torque,
            Sample::Telemetry(_) => Topic::Telemetry,
            Sample::Event(_) => Topic::Events,
            Sample::Status(_) => Topic::Status,
        }
    }
}

/// A sample with the id of its publisher and the time the recorder took it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Captured {
    /// The sample.
    pub sample: Sample,
    /// iceoryx2 publisher id (distinguishes publishers of one service).
    pub publisher: u128,
    /// When the recorder received it, ns, `CLOCK_MONOTONIC`.
    pub received_ns: u64,
}

type Sub<T> = Option<Subscriber<ipc::Service, T, ()>>;

/// The recorder's subscribers (only those of the selected topics exist).
#[derive(Debug)]
pub struct RecorderPorts {
    names: ServiceNames,
    joint_state: Sub<JointState>,
    torque: Sub<TorqueCommand>,
    telemetry: Sub<Telemetry>,
    events: Sub<Event>,
    status: Sub<Status>,
    scratch: Vec<Captured>,
    // Dropped last: the ports above belong to this node.
    _node: Node<ipc::Service>,
}

macro_rules! drain {
    ($self:ident, $field:ident, $name:ident, $variant:ident, $out:ident, $count:ident) => {
        if let Some(sub) = &$self.$field {
            while let Some(s) = sub.receive().map_err(err("receive", $self.names.$name()))? {
                $out.push(Captured {
                    sample: Sample::$variant(*s),
                    publisher: s.header().publisher_id().value(),
                    received_ns: monotonic_ns(),
                });
                $count += 1;
            }
        }
    };
}

impl RecorderPorts {
    /// Creates the node `node_name` and subscribes to `topics` under `prefix`, each with the
    /// deepest queue the service allows.
    pub fn open(prefix: &str, topics: TopicSet, node_name: &str) -> Result<Self, RecorderError> {
        let names = ServiceNames::new(prefix)?;
        let node = create_node(node_name)?;
        macro_rules! sub {
            ($topic:expr, $factory:ident, $name:ident, $buf:expr) => {
                if topics.contains($topic) {
                    Some(
                        $factory(&node, &names)?
                            .subscriber_builder()
                            .buffer_size($buf)
                            .create()
                            .map_err(err("create subscriber", names.$name()))?,
                    )
                } else {
                    None
                }
            };
        }
        Ok(RecorderPorts {
            joint_state: sub!(
                Topic::JointState,
                joint_state,
                joint_state,
                qos::JOINT_STATE_MAX_BUFFER
            ),
            torque: sub!(Topic::Torque, torque, torque, qos::TORQUE_MAX_BUFFER),
            telemetry: sub!(
                Topic::Telemetry,
                telemetry,
                telemetry,
                qos::TELEMETRY_MAX_BUFFER
            ),
            events: sub!(Topic::Events, events, events, qos::EVENTS_MAX_BUFFER),
            status: sub!(Topic::Status, status, status, qos::STATUS_MAX_BUFFER),
            scratch: Vec::with_capacity(qos::TORQUE_MAX_BUFFER),
            names,
            _node: node,
        })
    }

    /// The service names in use.
    pub fn names(&self) -> &ServiceNames {
        &self.names
    }

    /// Moves every queued sample into `out`; returns how many. Status comes first, so
    /// telemetry finds the name of its mechanism. Torque commands are taken *before* joint
    /// states but placed after them: the state a command answers was published before it,
    /// so it is then already in `out` or in an earlier batch.
    pub fn drain_into(&mut self, out: &mut Vec<Captured>) -> Result<usize, RecorderError> {
        let mut n = 0;
        let mut torques = std::mem::take(&mut self.scratch);
        torques.clear();
        drain!(self, torque, torque, Torque, torques, n);
        drain!(self, status, status, Status, out, n);
        drain!(self, joint_state, joint_state, JointState, out, n);
        out.append(&mut torques);
        self.scratch = torques;
        drain!(self, telemetry, telemetry, Telemetry, out, n);
        drain!(self, events, events, Event, out, n);
        Ok(n)
    }
}

/// Publishers on every recorded service, for tests and demos (takes the single `torque`
/// publisher slot: never use it beside a running controller).
#[derive(Debug)]
pub struct SamplePublishers {
    names: ServiceNames,
    joint_state: Publisher<ipc::Service, JointState, ()>,
    torque: Publisher<ipc::Service, TorqueCommand, ()>,
    telemetry: Publisher<ipc::Service, Telemetry, ()>,
    events: Publisher<ipc::Service, Event, ()>,
    status: Publisher<ipc::Service, Status, ()>,
    _node: Node<ipc::Service>,
}

impl SamplePublishers {
    /// Creates the node `node_name` and a publisher on every service under `prefix`.
    pub fn open(prefix: &str, node_name: &str) -> Result<Self, RecorderError> {
        let names = ServiceNames::new(prefix)?;
        let node = create_node(node_name)?;
        macro_rules! publ {
            ($factory:ident, $name:ident) => {
                $factory(&node, &names)?
                    .publisher_builder()
                    .create()
                    .map_err(err("create publisher", names.$name()))?
            };
        }
        Ok(SamplePublishers {
            joint_state: publ!(joint_state, joint_state),
            torque: publ!(torque, torque),
            telemetry: publ!(telemetry, telemetry),
            events: publ!(events, events),
            status: publ!(status, status),
            names,
            _node: node,
        })
    }

    /// Publishes `sample` on its service.
    pub fn publish(&self, sample: &Sample) -> Result<(), RecorderError> {
        match sample {
            Sample::JointState(s) => self
                .joint_state
                .send_copy(*s)
                .map_err(err("send", self.names.joint_state()))?,
            Sample::Torque(s) => self
                .torque
                .send_copy(*s)
                .map_err(err("send", self.names.torque()))?,
            Sample::Telemetry(s) => self
                .telemetry
                .send_copy(*s)
                .map_err(err("send", self.names.telemetry()))?,
            Sample::Event(s) => self
                .events
                .send_copy(*s)
                .map_err(err("send", self.names.events()))?,
            Sample::Status(s) => self
                .status
                .send_copy(*s)
                .map_err(err("send", self.names.status()))?,
        };
        Ok(())
    }

    /// Connects subscribers that appeared since the last send on `topic` (sending does it
    /// too) and hands them the service's history.
    pub fn update_connections(&self, topic: Topic) -> Result<(), RecorderError> {
        use iceoryx2::port::update_connections::UpdateConnections;
        let r = match topic {
            Topic::JointState => self.joint_state.update_connections(),
            Topic::Torque => self.torque.update_connections(),
            Topic::Telemetry => self.telemetry.update_connections(),
            Topic::Events => self.events.update_connections(),
            Topic::Status => self.status.update_connections(),
        };
        r.map_err(|e| RecorderError::Iceoryx {
            what: "update connections",
            service: topic.name().to_owned(),
            reason: e.to_string(),
        })
    }
}
