//! systemd notifications (`Type=notify`): `READY=1`, `STATUS=…`, `WATCHDOG=1`,
//! `RELOADING=1`, `STOPPING=1`. Without `NOTIFY_SOCKET` (not started by systemd) every call
//! is a no-op. Called from the non-RT thread only.

use std::time::Duration;

use sd_notify::NotifyState;

fn send(states: &[NotifyState]) {
    if std::env::var_os("NOTIFY_SOCKET").is_none() {
        return;
    }
    if let Err(e) = sd_notify::notify(states) {
        eprintln!("trocard: sd_notify failed: {e}");
    }
}

/// `READY=1`: services are up, the plant is seen and the first controller accepted.
pub fn ready() {
    send(&[NotifyState::Ready]);
}

/// `RELOADING=1` with the monotonic timestamp systemd requires.
pub fn reloading() {
    match NotifyState::monotonic_usec_now() {
        Ok(t) => send(&[NotifyState::Reloading, t]),
        Err(_) => send(&[NotifyState::Reloading]),
    }
}

/// `STOPPING=1`.
pub fn stopping() {
    send(&[NotifyState::Stopping]);
}

/// `STATUS=<text>`.
pub fn status(text: &str) {
    send(&[NotifyState::Status(text)]);
}

/// `WATCHDOG=1`: the RT loop made progress since the last ping.
pub fn watchdog() {
    send(&[NotifyState::Watchdog]);
}

/// The watchdog interval systemd asks for (`WatchdogSec=`), if any.
pub fn watchdog_interval() -> Option<Duration> {
    sd_notify::watchdog_enabled()
}
