//! The daemon's systemd protocol, against a fake `NOTIFY_SOCKET`: `READY=1` only after
//! the plant is seen and the first controller accepted, `STATUS=` lines, `WATCHDOG=1`
//! while the loop runs, `STOPPING=1` on SIGTERM.
#![allow(clippy::unwrap_used)]

use std::os::unix::net::UnixDatagram;
use std::process::Command;
use std::time::{Duration, Instant};

use trocar_e2e::{Proc, Rig, SimOpts, bins, serial};

fn read_all(sock: &UnixDatagram, out: &mut Vec<String>) {
    let mut buf = [0u8; 4096];
    while let Ok(n) = sock.recv(&mut buf) {
        out.push(String::from_utf8_lossy(&buf[..n]).into_owned());
    }
}

fn wait_for(sock: &UnixDatagram, out: &mut Vec<String>, what: &str, timeout: Duration) {
    let end = Instant::now() + timeout;
    while !out.iter().any(|m| m.contains(what)) {
        read_all(sock, out);
        assert!(
            Instant::now() < end,
            "no {what:?} within {timeout:?}: {out:?}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn ready_status_watchdog_and_stopping() {
    let _g = serial();
    let rig = Rig::new("systemd").unwrap();
    let sock_path = rig.path("notify.sock");
    let sock = UnixDatagram::bind(&sock_path).unwrap();
    sock.set_nonblocking(true).unwrap();
    let cfg = rig
        .daemon_config(
            "trocard.toml",
            1000.0,
            "[controller]\nmechanism = \"joint_hold\"\n",
        )
        .unwrap();
    let mut cmd = Command::new(&bins().daemon);
    cmd.arg("--config")
        .arg(&cfg)
        .env("NOTIFY_SOCKET", &sock_path)
        .env("WATCHDOG_USEC", "100000");
    let mut daemon = Proc::spawn("trocard", cmd, rig.path("trocard.log")).unwrap();
    let mut msgs = Vec::new();
    wait_for(
        &sock,
        &mut msgs,
        "STATUS=waiting for the plant",
        Duration::from_secs(30),
    );
    // No plant yet: not ready.
    std::thread::sleep(Duration::from_millis(300));
    read_all(&sock, &mut msgs);
    assert!(!msgs.iter().any(|m| m.contains("READY=1")), "{msgs:?}");
    let opts = SimOpts {
        duration_s: None,
        extra: vec!["--max-timeouts=0".into()],
        ..SimOpts::lockstep(1000.0, 1.0)
    };
    let _sim = rig.start_sim(&opts, "sim.log").unwrap();
    wait_for(&sock, &mut msgs, "READY=1", Duration::from_secs(30));
    wait_for(&sock, &mut msgs, "STATUS=running", Duration::from_secs(30));
    let pings = |m: &Vec<String>| m.iter().filter(|x| x.contains("WATCHDOG=1")).count();
    let before = pings(&msgs);
    let end = Instant::now() + Duration::from_secs(30);
    while pings(&msgs) < before + 3 {
        read_all(&sock, &mut msgs);
        assert!(Instant::now() < end, "watchdog pings stopped: {msgs:?}");
        std::thread::sleep(Duration::from_millis(5));
    }
    daemon.signal(libc::SIGTERM);
    wait_for(&sock, &mut msgs, "STOPPING=1", Duration::from_secs(30));
    assert_eq!(
        daemon.wait_exit(Duration::from_secs(20)).unwrap(),
        Some(0),
        "{}",
        daemon.log_text()
    );
}
