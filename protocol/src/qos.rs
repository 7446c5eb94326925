//! Quality-of-service settings of every service, in one place.
//!
//! Every process opens services with `open_or_create` and exactly these values, so the
//! first one to start creates a service the others accept. Publish-subscribe services use
//! safe overflow (a full subscriber queue drops its oldest sample; a publisher never blocks).

/// Maximum nodes attached to any one service.
pub const MAX_NODES: usize = 32;
/// Safe overflow on every publish-subscribe service: the newest sample always gets through.
pub const SAFE_OVERFLOW: bool = true;

/// `joint_state`: history kept for late subscribers (the newest state).
pub const JOINT_STATE_HISTORY: usize = 1;
/// `joint_state`: largest subscriber queue the service supports (recorders).
pub const JOINT_STATE_MAX_BUFFER: usize = 4096;
/// `joint_state`: queue of a real-time reader, which only wants the newest state.
pub const JOINT_STATE_RT_BUFFER: usize = 1;
/// `joint_state`: publishers (the plant).
pub const JOINT_STATE_MAX_PUBLISHERS: usize = 1;
/// `joint_state`: subscribers (daemon, recorder, tools).
pub const JOINT_STATE_MAX_SUBSCRIBERS: usize = 8;

/// `torque`: no history, so a restarted plant never sees an answer meant for an earlier run.
pub const TORQUE_HISTORY: usize = 0;
/// `torque`: largest subscriber queue: 0.5 s at 8 kHz for a recorder (the plant uses
/// [`TORQUE_PLANT_BUFFER`]).
pub const TORQUE_MAX_BUFFER: usize = 4096;
/// `torque`: queue of the plant's subscriber (it drains and keeps the matching `seq`).
pub const TORQUE_PLANT_BUFFER: usize = 16;
/// `torque`: one publisher, so two controllers can never command the robot at once.
pub const TORQUE_MAX_PUBLISHERS: usize = 1;
/// `torque`: subscribers (the plant, recorder, tools).
pub const TORQUE_MAX_SUBSCRIBERS: usize = 8;

/// `telemetry`: history kept for late subscribers.
pub const TELEMETRY_HISTORY: usize = 1;
/// `telemetry`: largest subscriber queue: 4 s at 1 kHz for a recorder.
pub const TELEMETRY_MAX_BUFFER: usize = 4096;
/// `telemetry`: publishers (the daemon).
pub const TELEMETRY_MAX_PUBLISHERS: usize = 1;
/// `telemetry`: subscribers.
pub const TELEMETRY_MAX_SUBSCRIBERS: usize = 8;

/// `events`: history: none, an event is not a state (a late joiner reads `status`).
pub const EVENTS_HISTORY: usize = 0;
/// `events`: largest subscriber queue.
pub const EVENTS_MAX_BUFFER: usize = 4096;
/// `events`: publishers (daemon, plant, tools).
pub const EVENTS_MAX_PUBLISHERS: usize = 4;
/// `events`: subscribers.
pub const EVENTS_MAX_SUBSCRIBERS: usize = 8;

/// `status`: history: late readers get the newest status at once.
pub const STATUS_HISTORY: usize = 1;
/// `status`: largest subscriber queue.
pub const STATUS_MAX_BUFFER: usize = 16;
/// `status`: publishers (the daemon).
pub const STATUS_MAX_PUBLISHERS: usize = 1;
/// `status`: subscribers.
pub const STATUS_MAX_SUBSCRIBERS: usize = 8;

/// `command`: servers (the daemon).
pub const COMMAND_MAX_SERVERS: usize = 1;
/// `command`: clients (tools) at once.
pub const COMMAND_MAX_CLIENTS: usize = 8;
/// `command`: requests a client may have in flight.
pub const COMMAND_MAX_ACTIVE_REQUESTS_PER_CLIENT: usize = 4;
/// `command`: responses buffered per pending request.
pub const COMMAND_MAX_RESPONSE_BUFFER: usize = 2;

/// `joint_state_ready` / `torque_ready`: event id notified after each sample.
pub const READY_EVENT_ID: usize = 1;
/// `joint_state_ready` / `torque_ready`: largest event id.
pub const READY_EVENT_ID_MAX: usize = 1;
/// `joint_state_ready` / `torque_ready`: notifiers.
pub const READY_MAX_NOTIFIERS: usize = 2;
/// `joint_state_ready` / `torque_ready`: listeners.
pub const READY_MAX_LISTENERS: usize = 8;
