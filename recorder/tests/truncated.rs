//! A file cut off mid-way (as by a crash) still reads up to its last complete chunk.
#![allow(clippy::unwrap_used)]

use std::io::Cursor;
use std::path::Path;

use trocar_recorder::derive::Deriver;
use trocar_recorder::ports::{Captured, Sample};
use trocar_recorder::read::read_bytes;
use trocar_recorder::{RecordingInfo, RecordingWriter, TopicSet};

mod common;

const K: u64 = 50; // messages per chunk (a flush after every K)
const CHUNKS: u64 = 12;

fn written_file() -> Vec<u8> {
    let info = RecordingInfo {
        prefix: "test".into(),
        topics: TopicSet::all(),
        note: String::new(),
    };
    let mut w = RecordingWriter::new(
        Cursor::new(Vec::new()),
        Path::new("mem.mcap"),
        &info,
        Deriver::none(),
    )
    .unwrap();
    for k in 0..K * CHUNKS {
        w.write(&Captured {
            sample: Sample::JointState(common::state(k)),
            publisher: 1,
            received_ns: 0,
        })
        .unwrap();
        if (k + 1) % K == 0 {
            w.flush().unwrap();
        }
    }
    let (_, cursor) = w.finish().unwrap();
    cursor.into_inner()
}

#[test]
fn every_complete_chunk_before_the_cut_is_read_and_nothing_else() {
    let full = written_file();
    let summary = mcap::Summary::read(&full).unwrap().unwrap();
    let chunks = &summary.chunk_indexes;
    // Messages per chunk from mcap's own indexed reader (the first chunk holds only the
    // schemas and channels, closed by the start metadata).
    let per_chunk: Vec<u64> = chunks
        .iter()
        .map(|c| summary.stream_chunk(&full, c).unwrap().count() as u64)
        .collect();
    assert_eq!(per_chunk.iter().sum::<u64>(), K * CHUNKS);
    assert_eq!(per_chunk.iter().filter(|&&n| n == K).count() as u64, CHUNKS);
    let whole = read_bytes(Path::new("full.mcap"), &full).unwrap();
    assert!(whole.indexed && whole.truncation.is_none());
    assert_eq!(whole.joint_states.len() as u64, K * CHUNKS);

    // Cut in the middle of every chunk and right after some; compare with the chunk index.
    let mut cuts: Vec<usize> = chunks
        .iter()
        .map(|c| (c.chunk_start_offset + c.chunk_length / 2) as usize)
        .collect();
    cuts.extend(
        chunks
            .iter()
            .take(3)
            .map(|c| (c.chunk_start_offset + c.chunk_length) as usize),
    );
    cuts.push(full.len() / 2);
    for cut in cuts {
        let complete: u64 = chunks
            .iter()
            .zip(&per_chunk)
            .filter(|(c, _)| (c.chunk_start_offset + c.chunk_length) as usize <= cut)
            .map(|(_, n)| n)
            .sum();
        let r = read_bytes(Path::new("cut.mcap"), &full[..cut]).unwrap();
        assert!(!r.indexed, "cut at {cut}: no summary section");
        assert_eq!(r.joint_states.len() as u64, complete, "cut at {cut}");
        for (k, m) in r.joint_states.iter().enumerate() {
            assert_eq!(m.seq, k as u64);
            assert_eq!(m.position, common::state(k as u64).q().unwrap());
        }
        // The start metadata (right after the schema chunk) is read when it is complete.
        let md = &summary.metadata_indexes[0];
        assert_eq!(md.name, trocar_recorder::writer::START_METADATA);
        let md_end = (md.offset + md.length) as usize;
        assert_eq!(r.start_metadata().is_some(), cut >= md_end, "cut at {cut}");
        assert!(r.end_summary().is_none());
    }
}

#[test]
fn a_file_cut_before_any_chunk_reads_empty_and_garbage_is_refused() {
    let full = written_file();
    // Cut inside the first chunk holding messages.
    let s = mcap::Summary::read(&full).unwrap().unwrap();
    let first = s
        .chunk_indexes
        .iter()
        .find(|c| s.stream_chunk(&full, c).unwrap().count() > 0)
        .unwrap()
        .chunk_start_offset as usize;
    let r = read_bytes(Path::new("head.mcap"), &full[..first + 3]).unwrap();
    assert!(r.joint_states.is_empty());
    assert!(r.truncation.is_some());
    assert!(read_bytes(Path::new("x"), b"not an mcap file").is_err());
}
