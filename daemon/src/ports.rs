//! Every iceoryx2 builder call of the daemon (and of its command client), so the
//! communication graph reads in one place.
//!
//! | service (`<prefix>/…`) | pattern | daemon side | thread |
//! |---|---|---|---|
//! | `joint_state` | pub-sub `JointState` | subscriber (buffer 1, newest wins) | RT |
//! | `joint_state_ready` | event | listener (wait strategy `event`) | RT |
//! | `torque` | pub-sub `TorqueCommand` | publisher | RT |
//! | `torque_ready` | event | notifier (after each command) | RT |
//! | `telemetry` | pub-sub `Telemetry` | publisher (one sample per tick, never blocks) | RT |
//! | `command` | request-response `CommandRequest` → `CommandResponse` | server | non-RT |
//! | `status` | pub-sub `Status` (history 1) | publisher | non-RT |
//! | `events` | pub-sub `Event` | publisher | non-RT |
//!
//! iceoryx2 ports of `ipc::Service` stay on the thread that created them, so the RT
//! thread and the non-RT thread each create their own node. Every service is opened with
//! `open_or_create` and the settings of `trocar_protocol::qos`, like the plant does.

use core::fmt::Display;
use core::time::Duration;

use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::Client;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::listener::ListenerWaitError;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::server::Server;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use trocar_protocol::{
    CommandRequest, CommandResponse, Event, JointState, NameError, ServiceNames, Status, Telemetry,
    TorqueCommand, qos,
};

/// An iceoryx2 operation failed.
#[derive(Debug, thiserror::Error)]
pub enum PortsError {
    /// The service prefix is invalid.
    #[error(transparent)]
    Names(#[from] NameError),
    /// iceoryx2 refused an operation.
    #[error("{what} on {service:?}: {reason}")]
    Iceoryx {
        /// The operation.
        what: &'static str,
        /// Service name (empty for node operations).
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

/// Creates a node named `name` (signal handling off: the binary installs its own).
pub fn create_node(name: &str) -> Result<Node<ipc::Service>, PortsError> {
    let fail = |what: &'static str, e: &dyn Display| PortsError::Iceoryx {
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

type PubSub<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;
type ReqResp = iceoryx2::service::port_factory::request_response::PortFactory<
    ipc::Service,
    CommandRequest,
    (),
    CommandResponse,
    (),
>;

fn joint_state_service(
    node: &Node<ipc::Service>,
    names: &ServiceNames,
) -> Result<PubSub<JointState>, PortsError> {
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
) -> Result<PubSub<TorqueCommand>, PortsError> {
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

/// The `telemetry` service (also opened by recorders and `trocarctl`).
pub fn telemetry_service(
    node: &Node<ipc::Service>,
    names: &ServiceNames,
) -> Result<PubSub<Telemetry>, PortsError> {
    let n = names.telemetry();
    node.service_builder(n)
        .publish_subscribe::<Telemetry>()
        .history_size(qos::TELEMETRY_HISTORY)
        .subscriber_max_buffer_size(qos::TELEMETRY_MAX_BUFFER)
        .enable_safe_overflow(qos::SAFE_OVERFLOW)
        .max_publishers(qos::TELEMETRY_MAX_PUBLISHERS)
        .max_subscribers(qos::TELEMETRY_MAX_SUBSCRIBERS)
        .max_nodes(qos::MAX_NODES)
        .open_or_create()
        .map_err(err("open or create service", n))
}

/// The `status` service.
pub fn status_service(
    node: &Node<ipc::Service>,
    names: &ServiceNames,
) -> Result<PubSub<Status>, PortsError> {
    let n = names.status();
    node.service_builder(n)
        .publish_subscribe::<Status>()
        .history_size(qos::STATUS_HISTORY)
        .subscriber_max_buffer_size(qos::STATUS_MAX_BUFFER)
        .enable_safe_overflow(qos::SAFE_OVERFLOW)
        .max_publishers(qos::STATUS_MAX_PUBLISHERS)
        .max_subscribers(qos::STATUS_MAX_SUBSCRIBERS)
        .max_nodes(qos::MAX_NODES)
        .open_or_create()
        .map_err(err("open or create service", n))
}

/// The `events` service.
pub fn events_service(
    node: &Node<ipc::Service>,
    names: &ServiceNames,
) -> Result<PubSub<Event>, PortsError> {
    let n = names.events();
    node.service_builder(n)
        .publish_subscribe::<Event>()
        .history_size(qos::EVENTS_HISTORY)
        .subscriber_max_buffer_size(qos::EVENTS_MAX_BUFFER)
        .enable_safe_overflow(qos::SAFE_OVERFLOW)
        .max_publishers(qos::EVENTS_MAX_PUBLISHERS)
        .max_subscribers(qos::EVENTS_MAX_SUBSCRIBERS)
        .max_nodes(qos::MAX_NODES)
        .open_or_create()
        .map_err(err("open or create service", n))
}

/// The `command` request-response service.
pub fn command_service(
    node: &Node<ipc::Service>,
    names: &ServiceNames,
) -> Result<ReqResp, PortsError> {
    let n = names.command();
    node.service_builder(n)
        .request_response::<CommandRequest, CommandResponse>()
        .max_servers(qos::COMMAND_MAX_SERVERS)
        .max_clients(qos::COMMAND_MAX_CLIENTS)
        .max_active_requests_per_client(qos::COMMAND_MAX_ACTIVE_REQUESTS_PER_CLIENT)
        .max_response_buffer_size(qos::COMMAND_MAX_RESPONSE_BUFFER)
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

/// Ports of the RT thread; create them on the RT thread.
#[derive(Debug)]
pub struct RtPorts {
    names: ServiceNames,
    state: Subscriber<ipc::Service, JointState, ()>,
    state_ready: Listener<ipc::Service>,
    torque: Publisher<ipc::Service, TorqueCommand, ()>,
    torque_ready: Notifier<ipc::Service>,
    telemetry: Publisher<ipc::Service, Telemetry, ()>,
    node: Node<ipc::Service>,
}

impl RtPorts {
    /// Node `trocard-rt` and the RT services under `prefix`.
    pub fn open(prefix: &str) -> Result<Self, PortsError> {
        let names = ServiceNames::new(prefix)?;
        let node = create_node("trocard-rt")?;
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
        let telemetry = telemetry_service(&node, &names)?
            .publisher_builder()
            .create()
            .map_err(err("create publisher", names.telemetry()))?;
        Ok(Self {
            names,
            state,
            state_ready,
            torque,
            torque_ready,
            telemetry,
            node,
        })
    }

    /// Drains the subscriber into `latest`; true if at least one sample arrived.
    pub fn receive_latest(&self, latest: &mut JointState) -> Result<bool, PortsError> {
        let mut got = false;
        while let Some(s) = self
            .state
            .receive()
            .map_err(err("receive", self.names.joint_state()))?
        {
            *latest = *s;
            got = true;
        }
        Ok(got)
    }

    /// Blocks until the plant notifies `joint_state_ready` or `timeout` passes.
    pub fn wait_state_ready(&self, timeout: Duration) -> Result<(), PortsError> {
        // A signal (SIGTERM, SIGINT) interrupting the wait is not an error: the caller
        // checks its stop flag next.
        match self.state_ready.timed_wait(|_| {}, timeout) {
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
            Err(e) => Err(err("wait", self.names.joint_state_ready())(e)),
        }
    }

    /// Publishes the torque command and notifies `torque_ready`.
    pub fn publish_torque(&self, cmd: &TorqueCommand) -> Result<(), PortsError> {
        let n = self.names.torque();
        self.torque.send_copy(*cmd).map_err(err("send", n))?;
        self.torque_ready
            .notify()
            .map_err(err("notify", self.names.torque_ready()))?;
        Ok(())
    }

    /// Publishes one telemetry sample; false if it could not be loaned or sent (dropped).
    pub fn publish_telemetry(&self, tel: &Telemetry) -> bool {
        self.telemetry.send_copy(*tel).is_ok()
    }

    /// Removes the resources of dead nodes (a killed plant); returns how many.
    pub fn cleanup_dead_nodes(&self) -> u64 {
        self.node.try_cleanup_dead_nodes().cleanups
    }
}

/// Ports of the non-RT thread.
#[derive(Debug)]
pub struct ControlPorts {
    names: ServiceNames,
    server: Server<ipc::Service, CommandRequest, (), CommandResponse, ()>,
    status: Publisher<ipc::Service, Status, ()>,
    events: Publisher<ipc::Service, Event, ()>,
    _node: Node<ipc::Service>,
}

/// A received command with the means to answer it.
pub type ActiveCommand =
    iceoryx2::active_request::ActiveRequest<ipc::Service, CommandRequest, (), CommandResponse, ()>;

impl ControlPorts {
    /// Node `trocard` and the non-RT services under `prefix`.
    pub fn open(prefix: &str) -> Result<Self, PortsError> {
        let names = ServiceNames::new(prefix)?;
        let node = create_node("trocard")?;
        let server = command_service(&node, &names)?
            .server_builder()
            .create()
            .map_err(err("create server", names.command()))?;
        let status = status_service(&node, &names)?
            .publisher_builder()
            .create()
            .map_err(err("create publisher", names.status()))?;
        let events = events_service(&node, &names)?
            .publisher_builder()
            .create()
            .map_err(err("create publisher", names.events()))?;
        Ok(Self {
            names,
            server,
            status,
            events,
            _node: node,
        })
    }

    /// The next command, if any.
    pub fn receive_command(&self) -> Result<Option<ActiveCommand>, PortsError> {
        self.server
            .receive()
            .map_err(err("receive", self.names.command()))
    }

    /// Answers `request` with `response`.
    pub fn respond(
        &self,
        request: &ActiveCommand,
        response: &CommandResponse,
    ) -> Result<(), PortsError> {
        request
            .send_copy(*response)
            .map_err(err("respond", self.names.command()))
    }

    /// Publishes the status.
    pub fn publish_status(&self, status: &Status) -> Result<(), PortsError> {
        self.status
            .send_copy(*status)
            .map(|_| ())
            .map_err(err("send", self.names.status()))
    }

    /// Publishes an event.
    pub fn publish_event(&self, event: &Event) -> Result<(), PortsError> {
        self.events
            .send_copy(*event)
            .map(|_| ())
            .map_err(err("send", self.names.events()))
    }
}

/// Why a command did not get an answer.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// Communication failed.
    #[error(transparent)]
    Ports(#[from] PortsError),
    /// No daemon serves `<prefix>/command`.
    #[error("no trocard serves {service:?} (is the daemon running with this --prefix?)")]
    NoServer {
        /// Service name.
        service: String,
    },
    /// The daemon did not answer in time.
    #[error("no answer on {service:?} within {timeout_s} s")]
    Timeout {
        /// Service name.
        service: String,
        /// Time waited, s.
        timeout_s: f64,
    },
}

/// The client side of `command` and a reader of `status`/`telemetry`/`events`
/// (used by `trocarctl` and the end-to-end tests).
#[derive(Debug)]
pub struct CommandClient {
    names: ServiceNames,
    service: ReqResp,
    client: Client<ipc::Service, CommandRequest, (), CommandResponse, ()>,
    status: Subscriber<ipc::Service, Status, ()>,
    node: Node<ipc::Service>,
}

impl CommandClient {
    /// Opens the command service and the status service under `prefix`.
    pub fn open(prefix: &str, node_name: &str) -> Result<Self, PortsError> {
        let names = ServiceNames::new(prefix)?;
        let node = create_node(node_name)?;
        let service = command_service(&node, &names)?;
        let client = service
            .client_builder()
            .create()
            .map_err(err("create client", names.command()))?;
        let status = status_service(&node, &names)?
            .subscriber_builder()
            .buffer_size(qos::STATUS_MAX_BUFFER)
            .create()
            .map_err(err("create subscriber", names.status()))?;
        Ok(Self {
            names,
            service,
            client,
            status,
            node,
        })
    }

    /// The service names.
    pub fn names(&self) -> &ServiceNames {
        &self.names
    }

    /// The node (to open more subscribers).
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// Sends `request` and waits up to `timeout` for the answer.
    pub fn call(
        &self,
        request: &CommandRequest,
        timeout: Duration,
    ) -> Result<CommandResponse, ClientError> {
        let service = self.names.command().as_str().to_owned();
        let start = std::time::Instant::now();
        // Wait for a server to exist (the daemon may be starting).
        while self.service.dynamic_config().number_of_servers() == 0 {
            if start.elapsed() >= timeout {
                return Err(ClientError::NoServer { service });
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let pending: PendingResponse<ipc::Service, CommandRequest, (), CommandResponse, ()> = self
            .client
            .send_copy(*request)
            .map_err(|e| PortsError::Iceoryx {
                what: "send request",
                service: service.clone(),
                reason: e.to_string(),
            })?;
        loop {
            if let Some(r) = pending.receive().map_err(|e| PortsError::Iceoryx {
                what: "receive response",
                service: service.clone(),
                reason: e.to_string(),
            })? {
                return Ok(*r);
            }
            if start.elapsed() >= timeout {
                return Err(ClientError::Timeout {
                    service,
                    timeout_s: timeout.as_secs_f64(),
                });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// The newest status, waiting up to `timeout` for one.
    pub fn status(&self, timeout: Duration) -> Result<Option<Status>, PortsError> {
        let start = std::time::Instant::now();
        loop {
            let mut latest = None;
            while let Some(s) = self
                .status
                .receive()
                .map_err(err("receive", self.names.status()))?
            {
                latest = Some(*s);
            }
            if latest.is_some() || start.elapsed() >= timeout {
                return Ok(latest);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// A telemetry subscriber with the largest queue.
    pub fn telemetry_subscriber(
        &self,
    ) -> Result<Subscriber<ipc::Service, Telemetry, ()>, PortsError> {
        telemetry_service(&self.node, &self.names)?
            .subscriber_builder()
            .buffer_size(qos::TELEMETRY_MAX_BUFFER)
            .create()
            .map_err(err("create subscriber", self.names.telemetry()))
    }

    /// An events subscriber with the largest queue.
    pub fn events_subscriber(&self) -> Result<Subscriber<ipc::Service, Event, ()>, PortsError> {
        events_service(&self.node, &self.names)?
            .subscriber_builder()
            .buffer_size(qos::EVENTS_MAX_BUFFER)
            .create()
            .map_err(err("create subscriber", self.names.events()))
    }
}
