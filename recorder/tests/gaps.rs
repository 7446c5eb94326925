//! A deliberately lossy publisher: the recorder counts exactly the skipped sequence numbers.
#![allow(clippy::unwrap_used)]

mod common;

use common::*;
use trocar_recorder::ports::{Sample, SamplePublishers};
use trocar_recorder::{RecordOptions, read_recording};

#[test]
fn skipped_sequence_numbers_are_counted_per_channel_and_written_to_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = out_file(&dir, "gaps.mcap");
    let prefix = prefix("gaps");
    let pubs = SamplePublishers::open(&prefix, "lossy-publisher").unwrap();
    let rec = Running::start(&path, RecordOptions::new(&prefix));

    // Joint states 0..200 without {10}, {50..=54}, {120, 121}: 3 gaps, 8 lost; then a plant
    // restart (seq back to 0..20): one reset, no loss.
    let skip_js = |k: u64| k == 10 || (50..=54).contains(&k) || k == 120 || k == 121;
    // Telemetry ticks 0..200 without every 40th from 40: 4 gaps (40, 80, 120, 160), 4 lost.
    let skip_tel = |k: u64| k > 0 && k.is_multiple_of(40);
    let mut samples = Vec::new();
    for k in 0..200 {
        if !skip_js(k) {
            samples.push(Sample::JointState(state(k)));
        }
        if !skip_tel(k) {
            samples.push(Sample::Telemetry(telemetry(k)));
        }
    }
    for k in 0..20 {
        samples.push(Sample::JointState(state(k)));
    }
    let published = samples.len() as u64;
    publish_paced(&pubs, &rec, &samples, 0);
    let summary = rec.finish();

    let js = summary.channel("/joint_state").unwrap().gaps.unwrap();
    assert_eq!((js.gaps, js.lost, js.resets, js.publishers), (3, 8, 1, 1));
    let tel = summary.channel("/telemetry").unwrap().gaps.unwrap();
    assert_eq!((tel.gaps, tel.lost, tel.resets), (4, 4, 0));
    assert_eq!(summary.gap_messages, 3 + 1 + 4);

    let r = read_recording(&path).unwrap();
    assert_eq!(r.joint_states.len() + r.telemetry.len(), published as usize);
    let js_gaps: Vec<_> = r
        .gaps
        .iter()
        .filter(|g| g.topic == "/joint_state")
        .collect();
    let got: Vec<(&str, u64, u64, u64)> = js_gaps
        .iter()
        .map(|g| (g.kind.as_str(), g.expected, g.got, g.lost))
        .collect();
    assert_eq!(
        got,
        vec![
            ("gap", 10, 11, 1),
            ("gap", 50, 55, 5),
            ("gap", 120, 122, 2),
            ("reset", 199, 0, 0)
        ]
    );
    assert_eq!(js_gaps[2].total_lost, 8);
    // The end summary in the file agrees with the returned one.
    assert_eq!(r.end_summary().unwrap(), summary);
}
