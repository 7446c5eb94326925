//! Every iceoryx2 builder call of the simulator, so the communication graph reads in one place.
//!
//! | service (`<prefix>/…`) | pattern | plant side | controller side |
//! |---|---|---|---|
//! | `joint_state` | pub-sub `JointState` | publisher | subscriber |
//! | `joint_state_ready` | event | notifier (after each state) | listener |
//! | `torque` | pub-sub `TorqueCommand` | subscriber | publisher |
//! | `torque_ready` | event | listener | notifier (after each command) |
//! | `events` | pub-sub `Event` | publisher (faults, recoveries) | — |
//!
//! [`ControllerPorts`] is the controller side, for tests and simple clients. All services
//! are opened with `open_or_create` and the settings of `trocar_protocol::qos`, so either
//! side may start first. Nodes disable iceoryx2's signal handling (the binary installs its
//! own) and, with iceoryx2's default configuration, remove the resources of dead nodes
//! (e.g. a `kill -9`ed peer or an earlier crashed run) when they are created.

use core::fmt::Display;
use core::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::listener::ListenerWaitError;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use trocar_protocol::{Event, JointState, NameError, ServiceNames, TorqueCommand, qos};

/// An iceoryx2 operation failed.
#[derive(Debug, thiserror::Error)]
pub enum PortsError {
    /// The service prefix is invalid.
    #[error(transparent)]
    Names(#[from] NameError),
    /// iceoryx2 refused an operation on a service.
    #[error("{what} on {service:?}: {reason}")]
    Iceoryx {
        /// The operation (`"create publisher"`, `"send"`, …).
        what: &'static str,
        /// Service name.
        service: String,
        /// iceoryx2's error.
        reason: String,
    },
}

fn err<E: Display>(what: &'static str, service: &ServiceName) -> impl FnOnce(E) -> PortsError {
    move |e| PortsError::Iceoryx {
        what,
        service: service.as_str().to_owned(),
        reason: e.to_string(),
    }
}

/// Creates a node named `name` with signal handling disabled (dead nodes are cleaned on creation).
fn create_node(name: &str) -> Result<Node<ipc::Service>, PortsError> {
    let fail = |what: &'static str| {
        move |e: &dyn Display| PortsError::Iceoryx {
            what,
            service: String::new(),
            reason: e.to_string(),
        }
    };
    let node_name = NodeName::new(name).map_err(|e| fail("node name")(&e))?;
    NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| fail("create node")(&e))
}

fn joint_state_service(
    node: &Node<ipc::Service>,
    names: &ServiceNames,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, JointState, ()>,
    PortsError,
> {
    let n = names.joint_state();
    node.service_builder(n)
        .publish_subscribe::<JointState>()
        .history_size(qos::JOINT_STATE_HISTORY)
        .subscriber_max_buffer_size(qos::JOINT_STATE_MAX_BUFFER)
        .enable_safe_overflow(qos::SAFE_OVERFLOW)
        .max_publishers(qos::JOINT_STATE_MAX_PUBLISHERS)
        .max_subscribers(qos::JOINT_STATE_MAX_SUBSCRIBERS)
        .max_nodes(qos::MAX_NODES)
        .open_or_create()
        .map_err(err("open or create service", n))
}

fn torque_service(
    node: &Node<ipc::Service>,
    names: &ServiceNames,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<
        ipc::Service,
        TorqueCommand,
        (),
    >,
    PortsError,
> {
    let n = names.torque();
    node.service_builder(n)
        .publish_subscribe::<TorqueCommand>()
        .history_size(qos::TORQUE_HISTORY)
        .subscriber_max_buffer_size(qos::TORQUE_MAX_BUFFER)
        .enable_safe_overflow(qos::SAFE_OVERFLOW)
        .max_publishers(qos::TORQUE_MAX_PUBLISHERS)
        .max_subscribers(qos::TORQUE_MAX_SUBSCRIBERS)
        .max_nodes(qos::MAX_NODES)
        .open_or_create()
        .map_err(err("open or create service", n))
}

fn ready_service(
    node: &Node<ipc::Service>,
    n: &ServiceName,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, PortsError> {
    node.service_builder(n)
        .event()
        .event_id_max_value(qos::READY_EVENT_ID_MAX)
        .max_notifiers(qos::READY_MAX_NOTIFIERS)
        .max_listeners(qos::READY_MAX_LISTENERS)
        .max_nodes(qos::MAX_NODES)
        .open_or_create()
        .map_err(err("open or create service", n))
}

/// The plant's ports: publishes joint states (and notifies), receives torque commands.
#[derive(Debug)]
pub struct PlantPorts {
    names: ServiceNames,
    state: Publisher<ipc::Service, JointState, ()>,
    state_ready: Notifier<ipc::Service>,
    torque: Subscriber<ipc::Service, TorqueCommand, ()>,
    torque_ready: Listener<ipc::Service>,
    events: Publisher<ipc::Service, Event, ()>,
    // Dropped last: ports above refer to services of this node.
    node: Node<ipc::Service>,
}

impl PlantPorts {
    /// Creates the node `trocar-sim` and opens (or creates) the plant's services under `prefix`.
    pub fn open(prefix: &str) -> Result<Self, PortsError> {
        let names = ServiceNames::new(prefix)?;
        let node = create_node("trocar-sim")?;
        let state = joint_state_service(&node, &names)?
            .publisher_builder()
            .create()
            .map_err(err("create publisher", names.joint_state()))?;
        let state_ready = ready_service(&node, names.joint_state_ready())?
            .notifier_builder()
            .default_event_id(EventId::new(qos::READY_EVENT_ID))
            .create()
            .map_err(err("create notifier", names.joint_state_ready()))?;
        let torque = torque_service(&node, &names)?
            .subscriber_builder()
            .buffer_size(qos::TORQUE_PLANT_BUFFER)
            .create()
            .map_err(err("create subscriber", names.torque()))?;
        let torque_ready = ready_service(&node, names.torque_ready())?
            .listener_builder()
            .create()
            .map_err(err("create listener", names.torque_ready()))?;
        let events = node
            .service_builder(names.events())
            .publish_subscribe::<Event>()
            .history_size(qos::EVENTS_HISTORY)
            .subscriber_max_buffer_size(qos::EVENTS_MAX_BUFFER)
            .enable_safe_overflow(qos::SAFE_OVERFLOW)
            .max_publishers(qos::EVENTS_MAX_PUBLISHERS)
            .max_subscribers(qos::EVENTS_MAX_SUBSCRIBERS)
            .max_nodes(qos::MAX_NODES)
            .open_or_create()
            .map_err(err("open or create service", names.events()))?
            .publisher_builder()
            .create()
            .map_err(err("create publisher", names.events()))?;
        Ok(Self {
            names,
            state,
            state_ready,
            torque,
            torque_ready,
            events,
            node,
        })
    }

    /// The service names in use.
    pub fn names(&self) -> &ServiceNames {
        &self.names
    }

    /// Publishes `state` and notifies `joint_state_ready`.
    pub fn publish_state(&self, state: &JointState) -> Result<(), PortsError> {
        let n = self.names.joint_state();
        self.state
            .loan_uninit()
            .map_err(err("loan", n))?
            .write_payload(*state)
            .send()
            .map_err(err("send", n))?;
        self.state_ready
            .notify()
            .map_err(err("notify", self.names.joint_state_ready()))?;
        Ok(())
    }

    /// Connects joint-state subscribers that appeared since the last send and hands them
    /// the newest state (history), so a controller started late sees the pending state.
    pub fn update_connections(&self) -> Result<(), PortsError> {
        self.state
            .update_connections()
            .map_err(err("update connections", self.names.joint_state()))
    }

    /// Takes the oldest queued torque command, if any.
    pub fn receive_torque(&self) -> Result<Option<TorqueCommand>, PortsError> {
        Ok(self
            .torque
            .receive()
            .map_err(err("receive", self.names.torque()))?
            .map(|s| *s))
    }

    /// Blocks until `torque_ready` is notified or `timeout` passes; drains all notifications.
    pub fn wait_torque_ready(&self, timeout: Duration) -> Result<(), PortsError> {
        // A signal (SIGTERM, SIGINT) interrupting the wait is not an error: the caller
        // checks its stop flag next.
        match self.torque_ready.timed_wait(|_| {}, timeout) {
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
            Err(e) => Err(err("wait", self.names.torque_ready())(e)),
        }
    }

    /// Publishes an event (faults, recoveries) on `events`.
    pub fn publish_event(&self, event: &Event) -> Result<(), PortsError> {
        self.events
            .send_copy(*event)
            .map_err(err("send", self.names.events()))?;
        Ok(())
    }

    /// Removes the resources of dead nodes (e.g. a killed controller); returns how many.
    pub fn cleanup_dead_nodes(&self) -> u64 {
        self.node.try_cleanup_dead_nodes().cleanups
    }
}

/// The controller side of the plant protocol (for tests and simple clients).
#[derive(Debug)]
pub struct ControllerPorts {
    names: ServiceNames,
    state: Subscriber<ipc::Service, JointState, ()>,
    state_ready: Listener<ipc::Service>,
    torque: Publisher<ipc::Service, TorqueCommand, ()>,
    torque_ready: Notifier<ipc::Service>,
    node: Node<ipc::Service>,
}

impl ControllerPorts {
    /// Creates a node named `node_name` and opens (or creates) the controller's services.
    pub fn open(prefix: &str, node_name: &str) -> Result<Self, PortsError> {
        let names = ServiceNames::new(prefix)?;
        let node = create_node(node_name)?;
        let state = joint_state_service(&node, &names)?
            .subscriber_builder()
            .buffer_size(qos::JOINT_STATE_RT_BUFFER)
            .create()
            .map_err(err("create subscriber", names.joint_state()))?;
        let state_ready = ready_service(&node, names.joint_state_ready())?
            .listener_builder()
            .create()
            .map_err(err("create listener", names.joint_state_ready()))?;
        let torque = torque_service(&node, &names)?
            .publisher_builder()
            .create()
            .map_err(err("create publisher", names.torque()))?;
        let torque_ready = ready_service(&node, names.torque_ready())?
            .notifier_builder()
            .default_event_id(EventId::new(qos::READY_EVENT_ID))
            .create()
            .map_err(err("create notifier", names.torque_ready()))?;
        Ok(Self {
            names,
            state,
            state_ready,
            torque,
            torque_ready,
            node,
        })
    }

    /// Takes the newest queued joint state, if any (older ones are dropped).
    pub fn receive_state(&self) -> Result<Option<JointState>, PortsError> {
        let mut latest = None;
        while let Some(s) = self
            .state
            .receive()
            .map_err(err("receive", self.names.joint_state()))?
        {
            latest = Some(*s);
        }
        Ok(latest)
    }

    /// Blocks until `joint_state_ready` is notified or `timeout` passes.
    pub fn wait_state_ready(&self, timeout: Duration) -> Result<(), PortsError> {
        // A signal (SIGTERM, SIGINT) interrupting the wait is not an error: the caller
        // checks its stop flag next.
        match self.state_ready.timed_wait(|_| {}, timeout) {
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
            Err(e) => Err(err("wait", self.names.joint_state_ready())(e)),
        }
    }

    /// Publishes `command` and notifies `torque_ready`.
    pub fn publish_torque(&self, command: &TorqueCommand) -> Result<(), PortsError> {
        let n = self.names.torque();
        self.torque
            .loan_uninit()
            .map_err(err("loan", n))?
            .write_payload(*command)
            .send()
            .map_err(err("send", n))?;
        self.torque_ready
            .notify()
            .map_err(err("notify", self.names.torque_ready()))?;
        Ok(())
    }

    /// The node's name, for diagnostics.
    pub fn node_name(&self) -> &str {
        self.node.name().as_str()
    }
}
