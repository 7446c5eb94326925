//! The real `trocar-sim` binary against small PD controllers over iceoryx2.
//!
//! Every test uses its own service prefix. Controllers that must die by SIGKILL run as a
//! child process: this test binary re-executed with `--exact child_pd_client` and the
//! `TROCAR_CHILD_PREFIX` environment variable. No assertion depends on timing.
#![allow(clippy::unwrap_used)]

use std::f64::consts::{FRAC_PI_3, FRAC_PI_6};
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use nalgebra::DMatrix;
use trocar_dynamics::{self as dynamics, Data, Model};
use trocar_protocol::ControllerPorts;
use trocar_protocol::{JointState, TorqueCommand, monotonic_ns};
use trocar_sim_plant::plant::{Plant, PlantConfig};

const URDF: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../models/panda_instrument.urdf"
);
/// The generic test pose of `config/sim.toml` (π/6 and −2π/3 written exactly).
const Q0: [f64; 7] = [0.0, FRAC_PI_6, 0.0, -2.0 * FRAC_PI_3, 0.0, 2.6, 0.0];
const OFFSET: [f64; 7] = [0.1, -0.1, 0.1, 0.1, -0.1, 0.1, 0.1];
/// Upper bound on any wait in these tests, so a broken plant fails instead of hanging.
const GIVE_UP: Duration = Duration::from_secs(120);

fn unique_prefix(test: &str) -> String {
    format!(
        "test/{}/{}/{}",
        std::process::id(),
        monotonic_ns() % 1_000_000_007,
        test
    )
}

fn q_ref() -> [f64; 7] {
    let mut q = Q0;
    for (qi, d) in q.iter_mut().zip(OFFSET) {
        *qi += d;
    }
    q
}

/// Starts the plant on `prefix` with the model, `q0` and the extra `args`.
fn spawn_plant(prefix: &str, summary: &std::path::Path, args: &[&str]) -> Child {
    let q0 = Q0.map(|q| format!("{q:e}")).join(",");
    Command::new(env!("CARGO_BIN_EXE_trocar-sim"))
        .args(["--urdf", URDF, "--q0", &q0, "--prefix", prefix])
        .arg("--summary")
        .arg(summary)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits for the plant to exit; returns its status, stdout+stderr and the summary JSON.
fn finish_plant(
    mut plant: Child,
    summary: &std::path::Path,
) -> (ExitStatus, String, serde_json::Value) {
    let start = Instant::now();
    let status = loop {
        if let Some(s) = plant.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > GIVE_UP {
            plant.kill().unwrap();
            panic!("trocar-sim did not exit");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut out = String::new();
    std::io::Read::read_to_string(&mut plant.stdout.take().unwrap(), &mut out).unwrap();
    std::io::Read::read_to_string(&mut plant.stderr.take().unwrap(), &mut out).unwrap();
    let text = std::fs::read_to_string(summary)
        .unwrap_or_else(|e| panic!("no summary ({e}); plant output:\n{out}"));
    (status, out, serde_json::from_str(&text).unwrap())
}

fn count(v: &serde_json::Value, key: &str) -> u64 {
    v[key]
        .as_u64()
        .unwrap_or_else(|| panic!("summary has no count {key}: {v}"))
}

/// What a client saw: every state seq received, every seq answered, and the flags.
#[derive(Debug, Default)]
struct ClientLog {
    received: Vec<u64>,
    answered: Vec<u64>,
    flags: Vec<u32>,
    last: Option<JointState>,
    states: Vec<JointState>,
}

/// The PD law of [`pd_client`]: `τ = g(q) + M(q_ref) (ω² (q_ref − q) − 2 ω q̇)`, ω = 20 rad/s,
/// a deterministic function of the state. Matrix gains give every mode the damping ratio 1
/// and `2 ω T = 0.04` per 1 kHz step, so the loop is stable with one sample of delay too
/// (diagonal gains `M_ii ω²` are not: the J1–J3 mode has far less inertia than `M_11`).
struct Pd {
    model: Model,
    data: Data,
    m: DMatrix<f64>,
    q_ref: [f64; 7],
}

impl Pd {
    fn new() -> Self {
        let model = Model::from_urdf_file(URDF).unwrap();
        let mut data = Data::new(&model);
        let q_ref = q_ref();
        let m: DMatrix<f64> = dynamics::crba(&model, &mut data, &q_ref).clone();
        Self {
            model,
            data,
            m,
            q_ref,
        }
    }

    fn torque(&mut self, q: &[f64], qd: &[f64]) -> Vec<f64> {
        let omega = 20.0;
        let a = nalgebra::DVector::from_iterator(
            7,
            (0..7).map(|i| omega * omega * (self.q_ref[i] - q[i]) - 2.0 * omega * qd[i]),
        );
        let g = dynamics::gravity_torques(&self.model, &mut self.data, q).clone();
        (g + &self.m * a).iter().copied().collect()
    }
}

/// How the PD client behaves.
#[derive(Debug, Clone, Copy, Default)]
struct Behaviour {
    /// Do not answer this one state (forces a lockstep timeout).
    skip_seq: Option<u64>,
    /// Stay silent until a state carries FLAG_FAULT.
    wait_for_fault: bool,
    /// Stop after this many states while recovered (realtime tests).
    stop_after_recovered: Option<usize>,
    /// Print `answered <seq>` every 50 answers (for the parent of a child client).
    report: bool,
}

/// [`Pd`] answering each state once until FLAG_FINAL.
fn pd_client(prefix: &str, behaviour: Behaviour) -> ClientLog {
    let mut pd = Pd::new();
    let ports = ControllerPorts::open(prefix, "pd-client").unwrap();
    let mut log = ClientLog::default();
    let mut seen_fault = false;
    let mut recovered_states = 0;
    let start = Instant::now();
    loop {
        assert!(
            start.elapsed() < GIVE_UP,
            "client gave up; log {:?}",
            log.received.last()
        );
        ports.wait_state_ready(Duration::from_millis(10)).unwrap();
        let Some(s) = ports.receive_state().unwrap() else {
            continue;
        };
        if log.last.is_some_and(|l| l.seq == s.seq) {
            continue;
        }
        log.received.push(s.seq);
        log.flags.push(s.flags);
        log.last = Some(s);
        log.states.push(s);
        if s.has(JointState::FLAG_FINAL) {
            return log;
        }
        let faulted = s.has(JointState::FLAG_FAULT);
        seen_fault |= faulted;
        if behaviour.wait_for_fault && !seen_fault {
            continue;
        }
        if seen_fault && !faulted {
            recovered_states += 1;
            if behaviour
                .stop_after_recovered
                .is_some_and(|n| recovered_states >= n)
            {
                return log;
            }
        }
        if behaviour.skip_seq == Some(s.seq) {
            continue;
        }
        let tau = pd.torque(s.q().unwrap(), s.qd().unwrap());
        let mut cmd = TorqueCommand::answering(&s, monotonic_ns(), &tau).unwrap();
        if faulted {
            cmd.flags |= TorqueCommand::FLAG_RECOVER;
        }
        ports.publish_torque(&cmd).unwrap();
        log.answered.push(s.seq);
        if behaviour.report && log.answered.len() % 50 == 0 {
            println!("answered {}", s.seq);
        }
    }
}

/// Runs as a separate controller process when started by a test (see module docs).
#[test]
fn child_pd_client() {
    let Ok(prefix) = std::env::var("TROCAR_CHILD_PREFIX") else {
        return;
    };
    pd_client(
        &prefix,
        Behaviour {
            report: true,
            ..Behaviour::default()
        },
    );
}

fn spawn_child_client(prefix: &str) -> Child {
    Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "child_pd_client",
            "--nocapture",
            "--test-threads=1",
        ])
        .env("TROCAR_CHILD_PREFIX", prefix)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// Reads the child's reports until it has answered at least `seq`.
fn wait_until_answered(child: &mut Child, seq: u64) {
    let out = child.stdout.as_mut().unwrap();
    for line in BufReader::new(out).lines() {
        let line = line.unwrap();
        if let Some(s) = line.strip_prefix("answered ")
            && s.trim().parse::<u64>().unwrap() >= seq
        {
            return;
        }
    }
    panic!("child client ended before answering seq {seq}");
}

#[test]
fn lockstep_answers_one_to_one_and_converges_to_the_setpoint() {
    // The first period has no answer yet: with one sample of delay the start-up brake
    // holds the arm over it; immediate application uses the answer to state 0 at once.
    for (delay, braked) in [("one-sample", 1), ("immediate", 0)] {
        lockstep_pd_run(delay, braked);
    }
}

fn lockstep_pd_run(delay: &str, braked: u64) {
    let dir = tempfile::tempdir().unwrap();
    let summary = dir.path().join("summary.json");
    let prefix = unique_prefix(&format!("lockstep_pd_{delay}"));
    let plant = spawn_plant(
        &prefix,
        &summary,
        &[
            "--mode",
            "lockstep",
            "--max-steps",
            "3000",
            "--delay",
            delay,
        ],
    );
    let log = pd_client(&prefix, Behaviour::default());
    let (status, out, s) = finish_plant(plant, &summary);
    assert!(status.success(), "{status}: {out}");
    // Every state 0..=3000 arrived exactly once and 0..3000 were answered exactly once.
    assert_eq!(log.received, (0..=3000).collect::<Vec<u64>>());
    assert_eq!(log.answered, (0..3000).collect::<Vec<u64>>());
    assert!(log.flags.iter().all(|f| f & JointState::FLAG_LOCKSTEP != 0));
    assert!(
        log.flags[..3000]
            .iter()
            .all(|f| f & JointState::FLAG_FINAL == 0)
    );
    assert_eq!(s["end"], "step_limit");
    assert_eq!(count(&s, "steps"), 3000);
    assert_eq!(count(&s, "answered"), 3000);
    for key in ["misses", "timeouts", "stale", "rejected", "faults"] {
        assert_eq!(count(&s, key), 0, "{key}: {s}");
    }
    assert_eq!(count(&s, "braked"), braked, "{s}");
    assert_eq!(s["delay"], delay.replace('-', "_"));
    // Converged: 3 s at 20 rad/s critically damped leaves e^-60 of the 0.1 rad step.
    let last = log.last.unwrap();
    let target = q_ref();
    for i in 0..7 {
        assert!(
            (last.q[i] - target[i]).abs() < 1e-4,
            "joint {i}: {} vs {}",
            last.q[i],
            target[i]
        );
        assert!(last.qd[i].abs() < 1e-3, "joint {i}: qd {}", last.qd[i]);
        // The summary's final state is the last published one (JSON keeps ~17 digits).
        let fq = s["final_q"][i].as_f64().unwrap();
        assert!(
            (fq - last.q[i]).abs() < 1e-12,
            "joint {i}: summary {fq}, state {}",
            last.q[i]
        );
    }
}

#[test]
fn lockstep_timeout_with_safe_stop_faults_and_recovers_on_request() {
    // Braked steps: 50 (timeout) and 51 (the recovery answer is not applied) in both
    // timings; with one sample of delay also step 0 (start-up, no answer acts yet) and 52
    // (the answer to 52, the first applied after the recovery, acts from step 53).
    for (delay, braked) in [("one-sample", 4), ("immediate", 2)] {
        lockstep_recover_run(delay, braked);
    }
}

fn lockstep_recover_run(delay: &str, braked: u64) {
    let dir = tempfile::tempdir().unwrap();
    let summary = dir.path().join("summary.json");
    let prefix = unique_prefix(&format!("lockstep_recover_{delay}"));
    let plant = spawn_plant(
        &prefix,
        &summary,
        &[
            "--max-steps",
            "200",
            "--timeout",
            "0.2",
            "--on-timeout",
            "safe-stop",
            "--delay",
            delay,
        ],
    );
    let log = pd_client(
        &prefix,
        Behaviour {
            skip_seq: Some(50),
            ..Behaviour::default()
        },
    );
    let (status, out, s) = finish_plant(plant, &summary);
    assert!(status.success(), "{status}: {out}");
    assert!(out.contains("FAULT"), "{out}");
    let fault = |seq: usize| log.flags[seq] & JointState::FLAG_FAULT != 0;
    let missed = |seq: usize| log.flags[seq] & JointState::FLAG_MISSED != 0;
    // 50 went unanswered: 51 is the first faulted state (braked step), answered with
    // FLAG_RECOVER; 52 is published without the fault and its answer is applied.
    assert!(!fault(50) && fault(51) && !fault(52) && !fault(200));
    assert!(missed(51) && !missed(52));
    assert_eq!(count(&s, "timeouts"), 1);
    assert_eq!(count(&s, "misses"), 1);
    assert_eq!(count(&s, "faults"), 1);
    assert_eq!(count(&s, "recoveries"), 1);
    assert_eq!(count(&s, "braked"), braked, "{s}");
    assert_eq!(count(&s, "answered"), 198);
    assert_eq!(s["faulted_at_exit"], false);
}

#[test]
fn lockstep_killed_controller_times_out_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let summary = dir.path().join("summary.json");
    let prefix = unique_prefix("lockstep_kill");
    let plant = spawn_plant(
        &prefix,
        &summary,
        &[
            "--max-steps",
            "1000000",
            "--timeout",
            "0.3",
            "--max-timeouts",
            "3",
        ],
    );
    let mut child = spawn_child_client(&prefix);
    wait_until_answered(&mut child, 200);
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let (status, out, s) = finish_plant(plant, &summary);
    assert_eq!(status.code(), Some(3), "{out}");
    assert_eq!(s["end"], "controller_lost");
    assert_eq!(count(&s, "timeouts"), 3);
    // Two timeouts were stepped with the held torque, the third ended the run.
    assert_eq!(count(&s, "misses"), 2);
    assert!(count(&s, "answered") >= 200);
    assert_eq!(count(&s, "steps"), count(&s, "answered") + 2);
    assert_eq!(count(&s, "faults"), 0);
    assert!(out.contains("controller lost"), "{out}");
}

#[test]
fn sigterm_while_lockstep_waits_for_an_answer_ends_cleanly_with_a_summary() {
    let dir = tempfile::tempdir().unwrap();
    let summary = dir.path().join("summary.json");
    let prefix = unique_prefix("lockstep_sigterm");
    // No controller: the plant sits in its (event) wait for the first answer.
    let plant = spawn_plant(
        &prefix,
        &summary,
        &["--max-steps", "1000", "--wait", "event"],
    );
    std::thread::sleep(Duration::from_millis(1500));
    // SAFETY: sending a signal to our own child process.
    unsafe { libc::kill(plant.id() as i32, libc::SIGTERM) };
    let (status, out, s) = finish_plant(plant, &summary);
    assert!(status.success(), "{status}: {out}");
    assert_eq!(s["end"], "signal", "{s}");
    assert_eq!(count(&s, "faults"), 0);
}

#[test]
fn lockstep_accepts_a_restarted_controller_after_a_kill() {
    let dir = tempfile::tempdir().unwrap();
    let summary = dir.path().join("summary.json");
    let prefix = unique_prefix("lockstep_restart");
    let plant = spawn_plant(
        &prefix,
        &summary,
        &["--max-steps", "600", "--timeout", "30"],
    );
    let mut first = spawn_child_client(&prefix);
    wait_until_answered(&mut first, 150);
    first.kill().unwrap();
    first.wait().unwrap();
    // The second controller's node cleans up the dead one (its torque publisher slot: the
    // service allows one publisher) and picks up the pending state from the history.
    let mut second = spawn_child_client(&prefix);
    let start = Instant::now();
    let status = loop {
        if let Some(st) = second.try_wait().unwrap() {
            break st;
        }
        assert!(start.elapsed() < GIVE_UP, "second client did not finish");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "second client failed: {status}");
    let (status, out, s) = finish_plant(plant, &summary);
    assert!(status.success(), "{status}: {out}");
    assert_eq!(s["end"], "step_limit");
    assert_eq!(count(&s, "answered"), 600);
    assert_eq!(count(&s, "timeouts"), 0);
}

#[test]
fn realtime_without_controller_faults_after_exactly_n_misses() {
    for (n, extra) in [(20u64, None), (5, Some("5"))] {
        let dir = tempfile::tempdir().unwrap();
        let summary = dir.path().join("summary.json");
        let prefix = unique_prefix(&format!("realtime_fault_{n}"));
        let mut args = vec!["--mode", "realtime", "--max-steps", "100"];
        if let Some(m) = extra {
            args.extend(["--max-misses", m]);
        }
        let plant = spawn_plant(&prefix, &summary, &args);
        let (status, out, s) = finish_plant(plant, &summary);
        assert!(status.success(), "{status}: {out}");
        assert_eq!(s["end"], "step_limit");
        assert_eq!(count(&s, "steps"), 100);
        assert_eq!(count(&s, "misses"), n, "{s}");
        assert_eq!(count(&s, "faults"), 1);
        assert_eq!(count(&s, "answered"), 0);
        assert_eq!(count(&s, "braked"), 100);
        assert_eq!(s["faulted_at_exit"], true);
        assert!(out.contains("FAULT"), "{out}");
        // With the gravity-compensated brake the arm stays where it started.
        for i in 0..7 {
            assert!((s["final_q"][i].as_f64().unwrap() - Q0[i]).abs() < 1e-6);
        }
    }
}

#[test]
fn realtime_fault_is_latched_until_the_controller_asks_to_recover() {
    let dir = tempfile::tempdir().unwrap();
    let summary = dir.path().join("summary.json");
    let prefix = unique_prefix("realtime_recover");
    // 100 Hz keeps a 10 ms budget per answer on a loaded machine.
    let plant = spawn_plant(
        &prefix,
        &summary,
        &[
            "--mode",
            "realtime",
            "--rate",
            "100",
            "--max-steps",
            "100000",
        ],
    );
    let log = pd_client(
        &prefix,
        Behaviour {
            wait_for_fault: true,
            stop_after_recovered: Some(100),
            ..Behaviour::default()
        },
    );
    // The client stayed silent until the fault, then recovered and drove the plant.
    let first_fault = log
        .flags
        .iter()
        .position(|f| f & JointState::FLAG_FAULT != 0)
        .unwrap();
    assert!(
        log.flags[first_fault..]
            .iter()
            .any(|f| f & JointState::FLAG_FAULT == 0),
        "never recovered"
    );
    // SIGTERM ends the run cleanly with a summary.
    // SAFETY: sending a signal to our own child process.
    unsafe { libc::kill(plant.id() as i32, libc::SIGTERM) };
    let (status, out, s) = finish_plant(plant, &summary);
    assert!(status.success(), "{status}: {out}");
    assert_eq!(s["end"], "signal");
    assert!(count(&s, "recoveries") >= 1, "{s}");
    assert!(count(&s, "faults") >= count(&s, "recoveries"));
    assert!(count(&s, "answered") >= 1);
}

#[test]
fn plant_restarts_over_the_leftovers_of_a_killed_plant() {
    let dir = tempfile::tempdir().unwrap();
    let summary = dir.path().join("summary.json");
    let prefix = unique_prefix("plant_crash");
    let mut crashed = spawn_plant(&prefix, &summary, &["--startup-timeout", "60"]);
    // Wait until the first plant has created its services, then kill it (SIGKILL).
    let err = crashed.stderr.take().unwrap();
    let ready = BufReader::new(err)
        .lines()
        .map_while(Result::ok)
        .any(|l| l.contains("trocar-sim: ready"));
    assert!(ready, "first plant never became ready");
    crashed.kill().unwrap();
    crashed.wait().unwrap();
    // Its publisher is dead but still registered; the new plant's node removes it.
    let plant = spawn_plant(&prefix, &summary, &["--max-steps", "100"]);
    let log = pd_client(&prefix, Behaviour::default());
    let (status, out, s) = finish_plant(plant, &summary);
    assert!(status.success(), "{status}: {out}");
    assert_eq!(log.received, (0..=100).collect::<Vec<u64>>());
    assert_eq!(count(&s, "answered"), 100);
}

/// Runs the plant for `steps` steps with `args` against the [`Pd`] client (started first,
/// so a realtime plant finds it listening); returns every state the client received.
fn scripted_run(name: &str, steps: u64, args: &[&str]) -> (Vec<JointState>, serde_json::Value) {
    let dir = tempfile::tempdir().unwrap();
    let summary = dir.path().join("summary.json");
    let prefix = unique_prefix(name);
    let p = prefix.clone();
    let client = std::thread::spawn(move || pd_client(&p, Behaviour::default()));
    std::thread::sleep(Duration::from_millis(300));
    let limit = steps.to_string();
    let mut all = vec!["--max-steps", limit.as_str()];
    all.extend_from_slice(args);
    let plant = spawn_plant(&prefix, &summary, &all);
    let log = client.join().unwrap();
    let (status, out, s) = finish_plant(plant, &summary);
    assert!(status.success(), "{status}: {out}");
    (log.states, s)
}

fn same_trajectory(a: &[JointState], b: &[JointState]) -> Result<(), String> {
    if a.len() != b.len() {
        return Err(format!("{} vs {} states", a.len(), b.len()));
    }
    for (x, y) in a.iter().zip(b) {
        if x.seq != y.seq {
            return Err(format!("seq {} vs {}", x.seq, y.seq));
        }
        for i in 0..7 {
            if x.q[i].to_bits() != y.q[i].to_bits() || x.qd[i].to_bits() != y.qd[i].to_bits() {
                return Err(format!(
                    "state {} joint {i}: q {} vs {}, qd {} vs {}",
                    x.seq, x.q[i], y.q[i], x.qd[i], y.qd[i]
                ));
            }
        }
    }
    Ok(())
}

#[test]
fn lockstep_and_realtime_give_the_same_trajectory_for_the_same_answers() {
    let steps = 150;
    let (lock, s) = scripted_run(
        "same_lockstep",
        steps,
        &["--mode", "lockstep", "--rate", "100"],
    );
    assert_eq!(lock.len() as u64, steps + 1);
    assert_eq!(s["delay"], "one_sample");
    // Realtime at 100 Hz (10 ms per answer); a run with a late answer on this shared
    // machine is not the same experiment, so it is repeated (at most three times).
    let mut tries = Vec::new();
    let real = loop {
        let (real, s) = scripted_run(
            "same_realtime",
            steps,
            &["--mode", "realtime", "--rate", "100"],
        );
        let missed = count(&s, "misses");
        if missed == 0 {
            break real;
        }
        tries.push(missed);
        assert!(
            tries.len() < 3,
            "realtime runs kept missing answers: {tries:?}"
        );
    };
    assert!(real.iter().all(|s| !s.has(JointState::FLAG_LOCKSTEP)));
    same_trajectory(&lock, &real).unwrap();

    // Paced lockstep (at most 2 s of plant time per second): the same trajectory, and the
    // 1.5 s of plant time take at least 0.75 s (a lower bound: the pace only ever slows).
    let t0 = std::time::Instant::now();
    let (paced, _) = scripted_run(
        "same_paced",
        steps,
        &["--mode", "lockstep", "--rate", "100", "--pace", "2"],
    );
    assert!(
        t0.elapsed() >= Duration::from_millis(750),
        "{:?}",
        t0.elapsed()
    );
    same_trajectory(&lock, &paced).unwrap();

    // The same answers applied over the period after the next state, integrated here with
    // the plant library (state 0 → 1 under the start-up brake, then the answer to k − 1
    // over [t_k, t_(k+1))): the published trajectory, bit for bit.
    let model = Model::from_urdf_file(URDF).unwrap();
    let mut plant = Plant::new(model, PlantConfig::default()).unwrap();
    plant.reset(&Q0, &[0.0; 7]).unwrap();
    plant.set_brake(Some(&[10.0; 7])).unwrap();
    let mut pd = Pd::new();
    let dt = 1.0 / 100.0;
    for k in 0..steps as usize {
        let tau = if k == 0 {
            plant.gravity_torques().to_vec()
        } else {
            plant.set_brake(None).unwrap();
            pd.torque(lock[k - 1].q().unwrap(), lock[k - 1].qd().unwrap())
        };
        plant.step(&tau, dt, &[]).unwrap();
        let next = &lock[k + 1];
        assert_eq!(plant.q(), next.q().unwrap(), "state {}", k + 1);
        assert_eq!(plant.qd(), next.qd().unwrap(), "state {}", k + 1);
    }

    // Not vacuous: applying each answer at once gives another trajectory.
    let (imm, _) = scripted_run(
        "same_immediate",
        steps,
        &[
            "--mode",
            "lockstep",
            "--rate",
            "100",
            "--delay",
            "immediate",
        ],
    );
    assert!(same_trajectory(&lock, &imm).is_err());
    let dq: f64 = lock
        .iter()
        .zip(&imm)
        .flat_map(|(a, b)| (0..7).map(move |i| (a.q[i] - b.q[i]).abs()))
        .fold(0.0, f64::max);
    assert!(
        dq > 1e-3,
        "one sample of delay changed the trajectory by only {dq} rad"
    );
}
