//! Property tests of every text the daemon or the tools accept from outside: the mechanism
//! file parser, the gain file parser, the task file parser, the daemon configuration and
//! the daemon's command handler (in-process, no RT thread). Inputs are arbitrary strings
//! and valid files mutated line- and token-wise (numbers replaced by NaN, infinities,
//! negatives, huge or wrongly typed values; lines deleted, duplicated, inserted; bytes
//! flipped; text cut). Properties: no panic; every rejection carries a non-empty reason;
//! whatever is accepted is valid (passive gains, a sane configuration). 256 cases each
//! by default, `PROPTEST_CASES=N` for more.
#![allow(clippy::unwrap_used)]

use std::cell::RefCell;
use std::path::Path;
use std::sync::{Arc, OnceLock};

use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use trocar_daemon::config::DaemonConfig;
use trocar_daemon::control::Control;
use trocar_daemon::ports::ControlPorts;
use trocar_daemon::shared::RtShared;
use trocar_dynamics::Model;
use trocar_e2e::workspace;
use trocar_mechanism::{GainSet, Mechanism};
use trocar_protocol::{COMMAND_PAYLOAD_CAPACITY, CommandKind, CommandRequest, PROTOCOL_VERSION};
use trocar_synthesis::task::TaskSpec;

fn model() -> Arc<Model> {
    static M: OnceLock<Arc<Model>> = OnceLock::new();
    M.get_or_init(|| {
        Arc::new(Model::from_urdf_file(workspace().join("models/panda_instrument.urdf")).unwrap())
    })
    .clone()
}

/// 256 cases unless `PROPTEST_CASES` says otherwise; `default` for slower targets.
fn config(default: u32) -> Config {
    let mut c = Config::default();
    if std::env::var_os("PROPTEST_CASES").is_none() {
        c.cases = default;
    }
    c.failure_persistence = None;
    c
}

fn files(dir: &str) -> Vec<(String, String)> {
    let mut v: Vec<(String, String)> = std::fs::read_dir(workspace().join(dir))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .map(|p| {
            (
                p.file_stem().unwrap().to_string_lossy().into_owned(),
                std::fs::read_to_string(&p).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

/// One mutation of a text.
#[derive(Debug, Clone)]
enum Edit {
    DeleteLine(usize),
    DuplicateLine(usize),
    InsertLine(usize, String),
    Truncate(usize),
    Number(usize, String),
    Byte(usize, u8),
}

fn value() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("nan".to_string()),
        Just("inf".to_string()),
        Just("-inf".to_string()),
        Just("-1.0".to_string()),
        Just("-0.0".to_string()),
        Just("0".to_string()),
        Just("1e308".to_string()),
        Just("1e-320".to_string()),
        Just("\"text\"".to_string()),
        Just("[]".to_string()),
        Just("{}".to_string()),
        Just("true".to_string()),
        any::<f64>().prop_map(|x| format!("{x:e}")),
        any::<i64>().prop_map(|x| x.to_string()),
    ]
}

fn line() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("[gains]".to_string()),
        Just("[[spring_damper]]".to_string()),
        Just("[extension]".to_string()),
        Just("[parameters]".to_string()),
        Just("name = \"x\"".to_string()),
        Just("mechanism = \"joint_hold\"".to_string()),
        Just("j1 = { k = -1.0, c = 1.0 }".to_string()),
        Just("tip_x = { k = nan, c = 1.0 }".to_string()),
        Just("coordinate = { kind = \"joint\", joint = \"panda_joint1\" }".to_string()),
        Just("kind = \"virtual_instrument\"".to_string()),
        Just("mass = -1".to_string()),
        Just("rate_hz = 0".to_string()),
        Just("[limits]".to_string()),
        Just("rate_limit = 1e12".to_string()),
        "\\PC{0,40}",
    ]
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        any::<usize>().prop_map(Edit::DeleteLine),
        any::<usize>().prop_map(Edit::DuplicateLine),
        (any::<usize>(), line()).prop_map(|(i, l)| Edit::InsertLine(i, l)),
        any::<usize>().prop_map(Edit::Truncate),
        (any::<usize>(), value()).prop_map(|(i, v)| Edit::Number(i, v)),
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Edit::Byte(i, b)),
    ]
}

/// Byte spans of the number tokens of `s`.
fn numbers(s: &str) -> Vec<(usize, usize)> {
    let b = s.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts =
            b[i].is_ascii_digit() || (b[i] == b'-' && i + 1 < b.len() && b[i + 1].is_ascii_digit());
        let boundary = i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_');
        if starts && boundary {
            let j0 = i;
            i += 1;
            while i < b.len() && (b[i].is_ascii_digit() || b"eE+-._".contains(&b[i])) {
                i += 1;
            }
            out.push((j0, i));
        } else {
            i += 1;
        }
    }
    out
}

fn apply(text: &str, edits: &[Edit]) -> String {
    let mut s = text.to_string();
    for e in edits {
        let mut lines: Vec<String> = s.lines().map(str::to_string).collect();
        let n = lines.len().max(1);
        match e {
            Edit::DeleteLine(i) => {
                if !lines.is_empty() {
                    lines.remove(i % n);
                }
                s = lines.join("\n");
            }
            Edit::DuplicateLine(i) => {
                if !lines.is_empty() {
                    let l = lines[i % n].clone();
                    lines.insert(i % n, l);
                }
                s = lines.join("\n");
            }
            Edit::InsertLine(i, l) => {
                lines.insert(i % (lines.len() + 1), l.clone());
                s = lines.join("\n");
            }
            Edit::Truncate(i) => {
                let mut k = i % (s.len() + 1);
                while !s.is_char_boundary(k) {
                    k -= 1;
                }
                s.truncate(k);
            }
            Edit::Number(i, v) => {
                let spans = numbers(&s);
                if !spans.is_empty() {
                    let (a, b) = spans[i % spans.len()];
                    s.replace_range(a..b, v);
                }
            }
            Edit::Byte(i, b) => {
                let mut bytes = s.into_bytes();
                if !bytes.is_empty() {
                    let k = i % bytes.len();
                    bytes[k] = *b;
                }
                s = String::from_utf8_lossy(&bytes).into_owned();
            }
        }
    }
    s
}

/// A mutated copy of one of `bases` (index, text), or an arbitrary string.
fn document(bases: usize) -> impl Strategy<Value = (usize, Option<Vec<Edit>>, String)> {
    prop_oneof![
        4 => (0..bases, prop::collection::vec(edit(), 1..6), Just(String::new()))
            .prop_map(|(i, e, s)| (i, Some(e), s)),
        1 => (0..bases, "\\PC{0,300}").prop_map(|(i, s)| (i, None, s)),
    ]
}

fn text_of(bases: &[(String, String)], doc: &(usize, Option<Vec<Edit>>, String)) -> String {
    match &doc.1 {
        Some(edits) => apply(&bases[doc.0].1, edits),
        None => doc.2.clone(),
    }
}

#[test]
fn mechanism_parser_never_panics_and_names_every_rejection() {
    let bases = files("config/mechanisms");
    let robot = model();
    let mut runner = TestRunner::new(config(256));
    let counts = RefCell::new((0u32, 0u32));
    runner
        .run(&document(bases.len()), |doc| {
            let text = text_of(&bases, &doc);
            match Mechanism::from_toml_str(&text, "fuzz.toml", robot.clone()) {
                Ok(m) => {
                    prop_assert!(m.n_springs() > 0);
                    counts.borrow_mut().0 += 1;
                }
                Err(e) => {
                    prop_assert!(
                        !e.to_string().trim().is_empty(),
                        "empty reason for {text:?}"
                    );
                    counts.borrow_mut().1 += 1;
                }
            }
            Ok(())
        })
        .unwrap();
    let (ok, err) = *counts.borrow();
    eprintln!("mechanism parser: {ok} accepted, {err} rejected");
    assert!(err > 0);
}

#[test]
fn gain_parser_never_panics_and_accepts_only_passive_finite_gains() {
    let bases = files("config/gains");
    let robot = model();
    // The mechanism each gain file is for.
    let mechs: Vec<Mechanism> = bases
        .iter()
        .map(|(_, text)| {
            let t: toml::Table = toml::from_str(text).unwrap();
            let name = t["mechanism"].as_str().unwrap();
            Mechanism::preset(name, robot.clone()).unwrap()
        })
        .collect();
    let mut runner = TestRunner::new(config(256));
    let counts = RefCell::new((0u32, 0u32));
    runner
        .run(&document(bases.len()), |doc| {
            let text = text_of(&bases, &doc);
            match GainSet::from_toml_str(&mechs[doc.0], &text, "fuzz.toml") {
                Ok(g) => {
                    prop_assert_eq!(g.k().len(), mechs[doc.0].n_springs());
                    prop_assert_eq!(g.c().len(), mechs[doc.0].n_springs());
                    for x in g.k().iter().chain(g.c()) {
                        prop_assert!(x.is_finite() && *x >= 0.0, "accepted {} in {:?}", x, text);
                    }
                    counts.borrow_mut().0 += 1;
                }
                Err(e) => {
                    prop_assert!(
                        !e.to_string().trim().is_empty(),
                        "empty reason for {text:?}"
                    );
                    counts.borrow_mut().1 += 1;
                }
            }
            Ok(())
        })
        .unwrap();
    let (ok, err) = *counts.borrow();
    eprintln!("gain parser: {ok} accepted, {err} rejected");
    assert!(ok > 0 && err > 0);
}

#[test]
fn task_parser_never_panics_and_names_every_rejection() {
    let bases = files("config/tasks");
    let mut runner = TestRunner::new(config(256));
    runner
        .run(&document(bases.len()), |doc| {
            let text = text_of(&bases, &doc);
            if let Err(e) = TaskSpec::from_toml_str(&text, "fuzz.toml") {
                prop_assert!(
                    !e.to_string().trim().is_empty(),
                    "empty reason for {text:?}"
                );
            }
            Ok(())
        })
        .unwrap();
}

#[test]
fn daemon_config_parser_never_panics_and_accepts_only_valid_settings() {
    let bases = files("config")
        .into_iter()
        .filter(|(n, _)| n == "trocard")
        .collect::<Vec<_>>();
    assert_eq!(bases.len(), 1);
    let dir = workspace().join("config");
    let mut runner = TestRunner::new(config(256));
    let counts = RefCell::new((0u32, 0u32));
    runner
        .run(&document(bases.len()), |doc| {
            let text = text_of(&bases, &doc);
            match DaemonConfig::from_toml_str(&text, Path::new("fuzz.toml"), &dir) {
                Ok(c) => {
                    prop_assert!(c.validate().is_ok());
                    prop_assert!(c.rate_hz.is_finite() && c.rate_hz >= 1.0);
                    prop_assert!(c.period_ns() > 0);
                    prop_assert!(c.limits.rate_limit.is_finite() && c.limits.rate_limit > 0.0);
                    prop_assert!(c.limits.ramp_s.is_finite() && c.limits.ramp_s >= 0.0);
                    counts.borrow_mut().0 += 1;
                }
                Err(e) => {
                    prop_assert!(
                        !e.to_string().trim().is_empty(),
                        "empty reason for {text:?}"
                    );
                    counts.borrow_mut().1 += 1;
                }
            }
            Ok(())
        })
        .unwrap();
    let (ok, err) = *counts.borrow();
    eprintln!("daemon config parser: {ok} accepted, {err} rejected");
    assert!(ok > 0 && err > 0);
}

/// Request documents: mutated mechanism files, controller documents and gain files, or
/// arbitrary bytes.
fn payload_bases() -> Vec<(String, String)> {
    let mut v = files("config/mechanisms");
    v.extend(files("config/gains"));
    v.push((
        "doc".into(),
        "preset = \"virtual_instrument\"\ngains_preset = \"paper_vi_w20\"\nreference = { kind = \"point\", position = [0.45, 0.0, 0.15] }\n".into(),
    ));
    v.push(("ping".into(), "query = \"gains\"\n".into()));
    v
}

#[test]
fn command_handler_answers_any_request_with_a_reason() {
    let robot = model();
    let prefix = format!("e2e/{}/properties_handler", std::process::id());
    let cfg_text = format!(
        "prefix = {prefix:?}\nrate_hz = 1000.0\nmodel = {:?}\n[controller]\nmechanism = \"joint_hold\"\n",
        workspace()
            .join("models/panda_instrument.urdf")
            .display()
            .to_string()
    );
    let cfg = DaemonConfig::from_toml_str(&cfg_text, Path::new("fuzz.toml"), &workspace()).unwrap();
    let initial = Control::initial_request(&cfg, &robot).unwrap();
    let (ch, _rt_side) = trocar_daemon::step::channels();
    let shared = Arc::new(RtShared::default());
    let ports = ControlPorts::open(&prefix).unwrap();
    let control = RefCell::new(Control::new(cfg, None, robot, ch, shared, ports, initial));
    let bases = payload_bases();
    let kinds = prop_oneof![
        8 => 1u32..=6,
        1 => any::<u32>(),
    ];
    let versions = prop_oneof![8 => Just(PROTOCOL_VERSION), 1 => any::<u32>()];
    let payload = prop_oneof![
        4 => document(bases.len()).prop_map(|d| text_of(&payload_bases(), &d).into_bytes()),
        1 => prop::collection::vec(any::<u8>(), 0..200),
    ];
    let lens = prop_oneof![8 => Just(None), 1 => any::<u32>().prop_map(Some)];
    let strategy = (versions, kinds, any::<u64>(), payload, lens);
    let mut runner = TestRunner::new(config(128));
    runner
        .run(&strategy, |(version, kind, id, bytes, len)| {
            let mut req = CommandRequest::new(CommandKind::Ping, id, "").unwrap();
            req.version = version;
            req.kind = kind;
            let n = bytes.len().min(COMMAND_PAYLOAD_CAPACITY);
            req.payload[..n].copy_from_slice(&bytes[..n]);
            req.len = len.unwrap_or(n as u32);
            let r = control.borrow_mut().answer(&req);
            prop_assert_eq!(r.version, PROTOCOL_VERSION);
            prop_assert_eq!(r.request_id, id);
            prop_assert_eq!(r.kind, kind);
            let reason = r.reason().unwrap();
            prop_assert!(!reason.trim().is_empty(), "empty reason for {:?}", req);
            if version != PROTOCOL_VERSION {
                prop_assert!(!r.accepted);
                prop_assert!(reason.contains("protocol version"), "{}", reason);
            }
            if !(1..=6).contains(&kind) {
                prop_assert!(!r.accepted);
            }
            // Nothing can be swapped in without a robot state.
            prop_assert_eq!(r.active_gain_set_id, 0);
            Ok(())
        })
        .unwrap();
}
