//! Writing captured samples to an MCAP file: one JSON channel per topic, zstd chunks, a gap
//! channel, and metadata records at the start and at the end.
//!
//! Crash behaviour: every [`RecordingWriter::flush`] closes the current chunk and flushes the
//! file, so a recorder killed between flushes leaves a file readable (linearly) up to its
//! last complete chunk. [`RecordingWriter::finish`] writes the summary section (chunk and
//! message indexes, statistics) that makes the file indexed.

use std::collections::BTreeMap;
use std::io::{Seek, Write};
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, WriteOptions};
use serde::Serialize;
use trocar_protocol::PROTOCOL_VERSION;

use crate::RecorderError;
use crate::derive::Deriver;
use crate::gaps::{GapCounter, GapTotals, SeqEvent};
use crate::messages::{
    EventMsg, GapMsg, Header, JointStateMsg, StatusMsg, TelemetryMsg, TorqueMsg,
};
use crate::ports::{Captured, Sample};
use crate::schema::{schema_json, schema_name};
use crate::summary::{ChannelSummary, RecordingSummary};
use crate::topics::{GAPS_CHANNEL, Topic, TopicSet};

/// Name of the metadata record written when recording starts.
pub const START_METADATA: &str = "trocar.recording.start";
/// Name of the metadata record written by a clean finish (counts and gaps as JSON).
pub const END_METADATA: &str = "trocar.recording.end";

/// Capacity of the ring of recent joint-state times used to pair torque commands.
const STATE_RING: usize = 4096;

/// What the start metadata records.
#[derive(Debug, Clone)]
pub struct RecordingInfo {
    /// Service prefix recorded.
    pub prefix: String,
    /// Topics recorded.
    pub topics: TopicSet,
    /// Free text (model, mechanism, command line).
    pub note: String,
}

#[derive(Debug, Default, Clone, Copy)]
struct ChannelStats {
    messages: u64,
    first_ns: Option<u64>,
    last_ns: Option<u64>,
}

/// Writes captured samples as MCAP.
pub struct RecordingWriter<W: Write + Seek> {
    path: PathBuf,
    mcap: mcap::Writer<W>,
    prefix: String,
    channel: [Option<u16>; 5],
    gap_channel: u16,
    sequence: [u32; 6],
    stats: [ChannelStats; 5],
    gaps: [GapCounter; 5],
    gap_messages: u64,
    deriver: Deriver,
    joint_names: Vec<String>,
    states: Box<[(u64, u64)]>,
    derived_tip: u64,
    derived_rcm: u64,
}

impl<W: Write + Seek> std::fmt::Debug for RecordingWriter<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingWriter")
            .field("path", &self.path)
            .field("prefix", &self.prefix)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

fn mcap_err(path: &Path) -> impl Fn(mcap::McapError) -> RecorderError + '_ {
    move |e| RecorderError::Mcap {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

impl<W: Write + Seek> RecordingWriter<W> {
    /// Starts an MCAP file on `out` (`path` names it in errors and the summary): zstd chunks of
    /// at most 1 MiB, single-threaded compression, schemas and channels of `info.topics`, the
    /// gap channel and the start metadata. `deriver` adds tip error / RCM distance.
    pub fn new(
        out: W,
        path: &Path,
        info: &RecordingInfo,
        deriver: Deriver,
    ) -> Result<Self, RecorderError> {
        let me = mcap_err(path);
        let mut mcap = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            .compression_threads(0)
            .chunk_size(Some(1024 * 1024))
            .profile("")
            .library(format!("trocar-recorder {}", env!("CARGO_PKG_VERSION")))
            .create(out)
            .map_err(&me)?;
        let mut channel = [None; 5];
        for t in info.topics.iter() {
            let schema = mcap
                .add_schema(
                    schema_name(Some(t)),
                    "jsonschema",
                    schema_json(Some(t)).as_bytes(),
                )
                .map_err(&me)?;
            channel[t.index()] = Some(
                mcap.add_channel(schema, t.channel(), "json", &BTreeMap::new())
                    .map_err(&me)?,
            );
        }
        let gs = mcap
            .add_schema(
                schema_name(None),
                "jsonschema",
                schema_json(None).as_bytes(),
            )
            .map_err(&me)?;
        let gap_channel = mcap
            .add_channel(gs, GAPS_CHANNEL, "json", &BTreeMap::new())
            .map_err(&me)?;
        let joint_names = deriver.joint_names();
        let mut meta = BTreeMap::new();
        meta.insert("prefix".to_owned(), info.prefix.clone());
        meta.insert(
            "topics".to_owned(),
            info.topics
                .iter()
                .map(Topic::name)
                .collect::<Vec<_>>()
                .join(","),
        );
        meta.insert("protocol_version".to_owned(), PROTOCOL_VERSION.to_string());
        meta.insert("clock".to_owned(), "CLOCK_MONOTONIC".to_owned());
        meta.insert(
            "start_ns".to_owned(),
            trocar_protocol::monotonic_ns().to_string(),
        );
        meta.insert("joint_names".to_owned(), joint_names.join(","));
        meta.insert("note".to_owned(), info.note.clone());
        mcap.write_metadata(&Metadata {
            name: START_METADATA.to_owned(),
            metadata: meta,
        })
        .map_err(&me)?;
        Ok(RecordingWriter {
            path: path.to_owned(),
            mcap,
            prefix: info.prefix.clone(),
            channel,
            gap_channel,
            sequence: [0; 6],
            stats: [ChannelStats::default(); 5],
            gaps: Default::default(),
            gap_messages: 0,
            deriver,
            joint_names,
            states: vec![(u64::MAX, 0); STATE_RING].into_boxed_slice(),
            derived_tip: 0,
            derived_rcm: 0,
        })
    }

    fn put<T: Serialize>(
        &mut self,
        slot: usize,
        channel: u16,
        log_time: u64,
        msg: &T,
    ) -> Result<(), RecorderError> {
        let bytes = serde_json::to_vec(msg).map_err(|e| RecorderError::Mcap {
            path: self.path.clone(),
            message: format!("encode JSON: {e}"),
        })?;
        let sequence = self.sequence[slot];
        self.sequence[slot] = sequence.wrapping_add(1);
        self.mcap
            .write_to_known_channel(
                &MessageHeader {
                    channel_id: channel,
                    sequence,
                    log_time,
                    publish_time: log_time,
                },
                &bytes,
            )
            .map_err(mcap_err(&self.path))
    }

    /// Writes one captured sample (and a gap record if its counter jumped).
    pub fn write(&mut self, c: &Captured) -> Result<(), RecorderError> {
        let topic = c.sample.topic();
        let Some(channel) = self.channel[topic.index()] else {
            return Ok(());
        };
        let (seq, t_ns) = match &c.sample {
            Sample::JointState(s) => (Some(s.seq), s.t_ns),
            Sample::Torque(s) => (Some(s.seq), s.t_ns),
            Sample::Telemetry(s) => (Some(s.tick), s.t_publish_ns),
            Sample::Event(s) => (Some(s.seq), s.t_ns),
            Sample::Status(s) => (None, s.t_ns),
        };
        // A sample without a time stamp is logged at its receive time.
        let log_time = if t_ns == 0 { c.received_ns } else { t_ns };
        if let Some(seq) = seq {
            let ev = self.gaps[topic.index()].observe(c.publisher, seq);
            self.gap(topic, c.publisher, ev, log_time)?;
        }
        let st = &mut self.stats[topic.index()];
        st.messages += 1;
        st.first_ns = Some(st.first_ns.map_or(log_time, |f| f.min(log_time)));
        st.last_ns = Some(st.last_ns.map_or(log_time, |l| l.max(log_time)));
        let slot = topic.index();
        match &c.sample {
            Sample::JointState(s) => {
                self.states[(s.seq % STATE_RING as u64) as usize] = (s.seq, s.t_ns);
                let m = JointStateMsg::from_sample(s, &self.joint_names);
                self.put(slot, channel, log_time, &m)
            }
            Sample::Torque(s) => {
                let (seq, t) = self.states[(s.seq % STATE_RING as u64) as usize];
                let m = TorqueMsg::from_sample(s, &self.joint_names, (seq == s.seq).then_some(t));
                self.put(slot, channel, log_time, &m)
            }
            Sample::Telemetry(s) => {
                let d = self.deriver.derive(s);
                self.derived_tip += u64::from(d.tip_error_m.is_some());
                self.derived_rcm += u64::from(d.rcm_distance_m.is_some());
                let name = self.deriver.mechanism_name(s.mechanism_id).to_owned();
                let m = TelemetryMsg::from_sample(s, &self.joint_names, &name, d);
                self.put(slot, channel, log_time, &m)
            }
            Sample::Event(s) => {
                let m = EventMsg::from_sample(s, c.publisher);
                self.put(slot, channel, log_time, &m)
            }
            Sample::Status(s) => {
                self.deriver
                    .on_status(s.mechanism_id, s.mechanism_name().unwrap_or_default());
                let m = StatusMsg::from_sample(s);
                self.put(slot, channel, log_time, &m)
            }
        }
    }

    fn gap(
        &mut self,
        topic: Topic,
        publisher: u128,
        ev: SeqEvent,
        log_time: u64,
    ) -> Result<(), RecorderError> {
        let (kind, expected, got, lost) = match ev {
            SeqEvent::InOrder => return Ok(()),
            SeqEvent::Gap {
                expected,
                got,
                lost,
            } => ("gap", expected, got, lost),
            SeqEvent::Reset { previous, got } => ("reset", previous, got, 0),
        };
        let m = GapMsg {
            header: Header::at(log_time),
            topic: topic.channel().to_owned(),
            publisher: format!("{publisher:x}"),
            kind: kind.to_owned(),
            expected,
            got,
            lost,
            total_lost: self.gaps[topic.index()].totals().lost,
        };
        self.gap_messages += 1;
        self.put(5, self.gap_channel, log_time, &m)
    }

    /// Closes the current chunk and flushes it to the file (bounds what a crash loses).
    pub fn flush(&mut self) -> Result<(), RecorderError> {
        self.mcap.flush().map_err(mcap_err(&self.path))
    }

    /// Gap totals of `topic` so far.
    pub fn gap_totals(&self, topic: Topic) -> GapTotals {
        self.gaps[topic.index()].totals()
    }

    /// Counts and gaps so far.
    pub fn summary(&self, complete: bool) -> RecordingSummary {
        let channels = Topic::ALL
            .into_iter()
            .filter(|t| self.channel[t.index()].is_some())
            .map(|t| {
                let s = self.stats[t.index()];
                ChannelSummary {
                    topic: t.channel().to_owned(),
                    messages: s.messages,
                    first_ns: s.first_ns,
                    last_ns: s.last_ns,
                    gaps: t.has_sequence().then(|| self.gaps[t.index()].totals()),
                }
            })
            .collect();
        RecordingSummary {
            path: self.path.clone(),
            prefix: self.prefix.clone(),
            complete,
            channels,
            gap_messages: self.gap_messages,
            derived_tip_error: self.derived_tip,
            derived_rcm_distance: self.derived_rcm,
        }
    }

    /// Writes the end metadata (the summary as JSON) and the MCAP summary section; returns the
    /// summary and the underlying writer.
    pub fn finish(mut self) -> Result<(RecordingSummary, W), RecorderError> {
        let summary = self.summary(true);
        let me = mcap_err(&self.path);
        let mut meta = BTreeMap::new();
        meta.insert(
            "summary".to_owned(),
            serde_json::to_string(&summary).unwrap_or_default(),
        );
        meta.insert(
            "end_ns".to_owned(),
            trocar_protocol::monotonic_ns().to_string(),
        );
        self.mcap
            .write_metadata(&Metadata {
                name: END_METADATA.to_owned(),
                metadata: meta,
            })
            .map_err(&me)?;
        self.mcap.finish().map_err(&me)?;
        Ok((summary, self.mcap.into_inner()))
    }
}
