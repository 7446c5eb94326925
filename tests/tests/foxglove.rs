//! Foxglove end to end: `trocarctl view` serves a running `trocard` + `trocar-sim` to the
//! reference Foxglove WebSocket client (`@foxglove/ws-protocol`, Node), across a daemon
//! restart, while `trocarctl record --model` records the same run. Checked:
//!
//! * the client gets `serverInfo` (with the `time` capability), the channel list and the
//!   messages; every `foxglove.*` message validates against the JSON Schemas Foxglove
//!   publishes (`@foxglove/schemas`, with ajv);
//! * the frame transforms, composed from `world` down each link, equal the forward
//!   kinematics of the joint state published at the same plant time;
//! * the view says when the daemon is gone (status message and stderr) and serves the
//!   restarted daemon without reconnecting;
//! * the recording's `/tf` and `/scene` decode (the `mcap` crate) and validate against the
//!   published schemas, and the schema trocar embeds has exactly the published fields.
//!
//! Needs Node and npm (`scripts/setup.sh` installs them); the npm packages pinned in
//! `tests/foxglove/package-lock.json` are installed once into `target/foxglove-npm/`.
#![allow(clippy::unwrap_used)]

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde_json::{Value, json};
use trocar_dynamics::{Data, Model, forward_kinematics};
use trocar_e2e::{Proc, Rig, SimOpts, bins, serial, workspace};

const RATE: f64 = 1000.0;
const PLANT_S: f64 = 1.5;

/// `target/foxglove-npm` with the client scripts and their pinned packages.
fn npm_dir() -> PathBuf {
    let src = workspace().join("tests/foxglove");
    let dir = workspace().join("target/foxglove-npm");
    std::fs::create_dir_all(&dir).unwrap();
    for f in [
        "package.json",
        "package-lock.json",
        "client.cjs",
        "validate.cjs",
    ] {
        std::fs::copy(src.join(f), dir.join(f)).unwrap();
    }
    let lock = std::fs::read(src.join("package-lock.json")).unwrap();
    let stamp = dir.join("node_modules/.trocar-lock");
    if std::fs::read(&stamp).ok().as_deref() != Some(&lock[..]) {
        let out = Command::new("npm")
            .args(["ci", "--no-audit", "--no-fund"])
            .current_dir(&dir)
            .output()
            .expect("npm is needed for the Foxglove client (scripts/setup.sh installs it)");
        assert!(
            out.status.success(),
            "npm ci in {}: {}",
            dir.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        std::fs::write(&stamp, &lock).unwrap();
    }
    dir
}

fn wait_for(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let end = Instant::now() + timeout;
    while !f() {
        assert!(Instant::now() < end, "{what} within {timeout:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn iso(v: &Value) -> Isometry3<f64> {
    let t = &v["translation"];
    let r = &v["rotation"];
    let f = |x: &Value| x.as_f64().unwrap();
    Isometry3::from_parts(
        Translation3::new(f(&t["x"]), f(&t["y"]), f(&t["z"])),
        UnitQuaternion::from_quaternion(Quaternion::new(
            f(&r["w"]),
            f(&r["x"]),
            f(&r["y"]),
            f(&r["z"]),
        )),
    )
}

/// World placement of every child frame of a `FrameTransforms` message.
fn compose(tf: &Value) -> HashMap<String, Isometry3<f64>> {
    let edges: HashMap<String, (String, Isometry3<f64>)> = tf["transforms"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            (
                t["child_frame_id"].as_str().unwrap().to_owned(),
                (t["parent_frame_id"].as_str().unwrap().to_owned(), iso(t)),
            )
        })
        .collect();
    let mut out = HashMap::new();
    for child in edges.keys() {
        let mut x = Isometry3::identity();
        let mut cur = child.clone();
        for _ in 0..=edges.len() {
            match edges.get(&cur) {
                Some((parent, e)) => {
                    x = e * x;
                    cur = parent.clone();
                }
                None => break,
            }
        }
        assert_eq!(cur, "world", "{child} does not reach the world frame");
        out.insert(child.clone(), x);
    }
    out
}

fn view_url(view: &Proc) -> Option<String> {
    view.log_text()
        .lines()
        .find(|l| l.starts_with("ws://"))
        .map(str::to_owned)
}

#[test]
fn view_serves_the_daemon_across_a_restart_and_recordings_validate() {
    let _g = serial();
    let npm = npm_dir();
    let rig = Rig::new("foxglove").unwrap();
    let model = workspace().join("models/panda_instrument.urdf");

    // The view first: it waits for a daemon.
    let mut cmd = Command::new(&bins().ctl);
    cmd.args([
        "view",
        "--prefix",
        &rig.prefix,
        "--port",
        "0",
        "--rate",
        "30",
    ])
    .arg("--model")
    .arg(&model)
    .current_dir(workspace());
    let mut view = Proc::spawn("trocarctl view", cmd, rig.path("view.log")).unwrap();
    wait_for("the view listens", Duration::from_secs(60), || {
        view_url(&view).is_some()
    });
    let url = view_url(&view).unwrap();
    assert!(
        url.starts_with("ws://127.0.0.1:"),
        "{url}: localhost by default"
    );

    let out = rig.path("client.json");
    let mut cmd = Command::new("node");
    cmd.arg(npm.join("client.cjs"))
        .arg(&url)
        .arg(&out)
        .arg("600");
    let mut client = Proc::spawn("node client", cmd, rig.path("client.log")).unwrap();
    wait_for("the client connects", Duration::from_secs(60), || {
        view.log_text().contains("client 1 connected")
    });

    let mcap = rig.path("run.mcap");
    let mut cmd = Command::new(&bins().ctl);
    cmd.arg("record")
        .arg(&mcap)
        .args(["--prefix", &rig.prefix])
        .arg("--model")
        .arg(&model)
        .current_dir(workspace());
    let mut record = Proc::spawn("trocarctl record", cmd, rig.path("record.log")).unwrap();
    wait_for("the recorder is ready", Duration::from_secs(60), || {
        record.log_text().contains("recording")
    });

    // The Prismatic Extension with the shipped gains synthesized for 1 kHz.
    let gains = workspace().join("config/gains/synth_pe_w20_1khz.toml");
    let cfg = rig
        .daemon_config(
            "trocard.toml",
            RATE,
            &format!(
                "[controller]\nmechanism = \"prismatic_extension\"\ngains_file = {:?}\n\
                 [reference]\nkind = \"eight\"\ntransition_s = 0.5\n",
                gains.display().to_string()
            ),
        )
        .unwrap();
    for run in 0..2 {
        let mut daemon = rig
            .start_daemon(&cfg, &format!("trocard{run}.log"))
            .unwrap();
        // Paced lockstep (never faster than real time): the display rate (30 Hz of
        // wall-clock time) sees the run as a viewer would, and the plant waits for every
        // answer, so a busy machine slows the run instead of costing it ticks.
        let opts = SimOpts {
            extra: vec!["--pace=1".into()],
            ..SimOpts::lockstep(RATE, PLANT_S)
        };
        let mut sim = rig.start_sim(&opts, &format!("sim{run}.log")).unwrap();
        assert_eq!(
            sim.wait_exit(Duration::from_secs(180)).unwrap(),
            Some(0),
            "{}",
            sim.log_text()
        );
        wait_for(
            "the view reports the loop gone",
            Duration::from_secs(30),
            || view.log_text().matches("daemon not connected").count() > run,
        );
        daemon.signal(libc::SIGTERM);
        daemon.wait_exit(Duration::from_secs(30)).unwrap();
    }
    record.signal(libc::SIGINT);
    assert_eq!(record.wait_exit(Duration::from_secs(60)).unwrap(), Some(0));
    client.signal(libc::SIGTERM);
    client.wait_exit(Duration::from_secs(30)).unwrap();
    view.signal(libc::SIGTERM);
    assert_eq!(
        view.wait_exit(Duration::from_secs(30)).unwrap(),
        Some(0),
        "{}",
        view.log_text()
    );
    let vlog = view.log_text();
    assert_eq!(
        vlog.matches("connected: telemetry from the daemon").count(),
        2,
        "{vlog}"
    );

    let r: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(r["errors"], json!([]), "client errors");
    assert_eq!(
        r["invalid"],
        json!([]),
        "messages failing the published schemas"
    );
    let caps = r["serverInfo"]["capabilities"].as_array().unwrap();
    assert!(caps.contains(&json!("time")), "{caps:?}");
    let topics: Vec<&str> = r["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["topic"].as_str().unwrap())
        .collect();
    for t in [
        "/joint_state",
        "/torque",
        "/telemetry",
        "/events",
        "/status",
        "/tf",
        "/scene",
        "/robot_description",
        "/view/stats",
    ] {
        assert!(topics.contains(&t), "{t} not advertised: {topics:?}");
    }
    // Status: "waiting", "not connected" twice (each removed when telemetry came back).
    let statuses: Vec<String> = r["statuses"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["message"].as_str().unwrap().to_owned())
        .collect();
    assert!(
        statuses
            .iter()
            .any(|s| s.contains("waiting for the daemon")),
        "{statuses:?}"
    );
    assert_eq!(
        statuses
            .iter()
            .filter(|s| s.contains("daemon not connected"))
            .count(),
        2,
        "{statuses:?}"
    );
    assert!(r["removed"].as_array().unwrap().len() >= 2);

    let msgs = r["messages"].as_array().unwrap();
    let of = |topic: &str| -> Vec<&Value> { msgs.iter().filter(|m| m["topic"] == topic).collect() };
    // The restarted daemon counts ticks from 0 again; the same connection carries both runs.
    let ticks: Vec<u64> = of("/telemetry")
        .iter()
        .map(|m| m["msg"]["tick"].as_u64().unwrap())
        .collect();
    let restarts = ticks.windows(2).filter(|w| w[1] < w[0]).count();
    assert_eq!(restarts, 1, "ticks {ticks:?}");
    assert!(ticks.len() >= 20, "{} telemetry messages", ticks.len());
    // Stamps are plant time; the ws log time equals the header stamp.
    for m in of("/telemetry") {
        let stamp = m["msg"]["header"]["stamp"]["sec"].as_u64().unwrap() * 1_000_000_000
            + m["msg"]["header"]["stamp"]["nsec"].as_u64().unwrap();
        assert_eq!(m["msg"]["sim_t_ns"].as_u64(), Some(stamp));
        assert_eq!(m["timestamp"].as_str().unwrap(), stamp.to_string());
        assert!(stamp <= (PLANT_S * 1e9) as u64);
    }

    // Frame transforms against forward kinematics of the joint state of the same instant.
    let m = Model::from_urdf_file(&model).unwrap();
    let links = std::fs::read_to_string(&model)
        .unwrap()
        .matches("<link name=")
        .count();
    assert!(links >= 12, "{links} links in {}", model.display());
    let mut data = Data::new(&m);
    // Each run's plant time starts at 0: a transform is matched with the joint state of
    // its stamp received last before it (the same run's).
    let mut states: HashMap<&str, &Value> = HashMap::new();
    let mut matched = 0;
    for msg in msgs {
        let stamp = msg["timestamp"].as_str().unwrap();
        if msg["topic"] == "/joint_state" {
            states.insert(stamp, msg);
            continue;
        }
        if msg["topic"] != "/tf" {
            continue;
        }
        let tf = msg;
        let Some(js) = states.get(stamp) else {
            continue;
        };
        let q: Vec<f64> = js["msg"]["position"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        forward_kinematics(&m, &mut data, &q);
        let world = compose(&tf["msg"]);
        // One transform per link of the URDF.
        assert_eq!(
            world.len(),
            links,
            "frames {:?}",
            world.keys().collect::<Vec<_>>()
        );
        for (name, x) in &world {
            let Some(id) = m.frame_id(name) else {
                assert_eq!(name, "panda_link0");
                continue;
            };
            let fk = data.frame_placement(id);
            assert!(
                (x.translation.vector - fk.translation.vector).norm() < 1e-9,
                "{name}: tf {:?} vs FK {:?}",
                x.translation,
                fk.translation
            );
            assert!(x.rotation.angle_to(&fk.rotation) < 1e-9, "{name}");
        }
        matched += 1;
    }
    assert!(
        matched >= 20,
        "{matched} transforms matched to joint states"
    );

    let desc = of("/robot_description");
    assert_eq!(desc.len(), 1);
    assert!(desc[0]["msg"]["data"].as_str().unwrap().contains("<robot"));
    let scene = of("/scene");
    assert!(scene.len() >= 20);
    let ids: Vec<&str> = scene[scene.len() / 2]["msg"]["entities"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["id"].as_str().unwrap())
        .collect();
    for id in [
        "arm",
        "instrument",
        "rcm",
        "reference",
        "tip",
        "mechanism",
        "forces",
    ] {
        assert!(ids.contains(&id), "{id} missing from {ids:?}");
    }
    let stats = of("/view/stats");
    assert!(!stats.is_empty());

    // The recording: decode /tf and /scene with the mcap crate, validate with Node.
    let bytes = std::fs::read(&mcap).unwrap();
    let mut by_schema: HashMap<String, (String, Vec<Value>)> = HashMap::new();
    let mut counts: HashMap<String, usize> = HashMap::new();
    for msg in mcap::MessageStream::new(&bytes).unwrap() {
        let msg = msg.unwrap();
        let schema = msg.channel.schema.as_ref().unwrap();
        if !schema.name.starts_with("foxglove.") {
            continue;
        }
        assert_eq!(schema.encoding, "jsonschema");
        assert_eq!(msg.channel.message_encoding, "json");
        let n = counts.entry(schema.name.clone()).or_default();
        *n += 1;
        let e = by_schema
            .entry(schema.name.clone())
            .or_insert_with(|| (String::from_utf8(schema.data.to_vec()).unwrap(), Vec::new()));
        // Every 5th message is plenty for the validator.
        if *n % 5 == 1 {
            e.1.push(serde_json::from_slice(&msg.data).unwrap());
        }
    }
    assert!(
        counts
            .get("foxglove.FrameTransforms")
            .is_some_and(|n| *n > 100),
        "{counts:?}"
    );
    assert!(
        counts.get("foxglove.SceneUpdate").is_some_and(|n| *n > 100),
        "{counts:?}"
    );
    let input: serde_json::Map<String, Value> = by_schema
        .into_iter()
        .map(|(k, (schema, messages))| (k, json!({"schema": schema, "messages": messages})))
        .collect();
    let input_path = rig.path("recorded.json");
    std::fs::write(&input_path, Value::Object(input).to_string()).unwrap();
    let report = validate(&npm, &input_path);
    for name in ["foxglove.FrameTransforms", "foxglove.SceneUpdate"] {
        let r = &report[name];
        assert!(r["checked"].as_u64().unwrap() > 20, "{name}: {r}");
        assert_eq!(r["invalid"], json!([]), "{name}");
        assert_eq!(
            r["fields"]["missing"],
            json!([]),
            "{name}: fields the published schema has"
        );
        assert_eq!(
            r["fields"]["extra"],
            json!([]),
            "{name}: fields the published schema lacks"
        );
    }
}

fn validate(npm: &Path, input: &Path) -> Value {
    let out = Command::new("node")
        .arg(npm.join("validate.cjs"))
        .arg(input)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "validate.cjs: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn the_view_refuses_a_network_address_without_the_network_flag() {
    let out = Command::new(&bins().ctl)
        .args([
            "view",
            "--prefix",
            "test/none",
            "--bind",
            "192.0.2.1",
            "--port",
            "0",
        ])
        .current_dir(workspace())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--network"), "{err}");
}

#[test]
fn the_view_says_when_it_listens_on_the_network() {
    let mut cmd = Command::new(&bins().ctl);
    cmd.args([
        "view",
        "--prefix",
        &trocar_e2e::prefix("view_network"),
        "--network",
        "--port",
        "0",
        "--duration",
        "0.5",
    ])
    .current_dir(workspace());
    let dir = tempfile::tempdir().unwrap();
    let mut p = Proc::spawn("trocarctl view", cmd, dir.path().join("view.log")).unwrap();
    assert_eq!(
        p.wait_exit(Duration::from_secs(60)).unwrap(),
        Some(0),
        "{}",
        p.log_text()
    );
    let log = p.log_text();
    assert!(log.contains("LISTENING ON THE NETWORK"), "{log}");
    assert!(log.contains("ws://0.0.0.0:"), "{log}");
}
