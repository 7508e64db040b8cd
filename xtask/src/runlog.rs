//! The run log: an MCAP file of JSON messages, one JSON Schema per channel, so that Foxglove can
//! plot the training losses and draw the trajectories.
//!
//! Channels (topic: content):
//! - `/config`: the run configuration with the git revision and the seed (one message).
//! - `/train/loss`: one message per epoch with every loss term.
//! - `/letters/trajectory`: per letter and method, the original and each reconstruction
//!   (single and noisy), in dataset units, as `x` and `y` arrays (plus `points`, for the 3D panel).
//! - `/koopman/eigenvalues`: eigenvalues of every fitted K, before and after eigenmode filtering.
//! - `/tables/table1` and `/tables/metrics`: the final tables.
//!
//! The file is written in zstd-compressed chunks under a temporary name beside it
//! (`atomic_file::temp_path`) and renamed to its final name when finished, so the final
//! name only ever holds a complete log; a run that is killed keeps every closed chunk in the
//! temporary file, and a Ctrl-C is caught by the runner and the log is finished properly.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use faer::MatRef;
use serde::Serialize;
use serde_json::json;

/// Every channel the run log writes: topic, schema name, JSON Schema.
pub fn channel_specs() -> Vec<(&'static str, &'static str, serde_json::Value)> {
    let num_array = json!({"type": "array", "items": {"type": "number"}});
    vec![
        (
            "/config",
            "kdmp.Config",
            json!({"type": "object", "properties": {
                "git_revision": {"type": "string"},
                "seed": {"type": "integer"},
                "config": {"type": "object"}
            }}),
        ),
        (
            "/train/loss",
            "kdmp.EpochLoss",
            json!({"type": "object", "properties": {
                "epoch": {"type": "integer"},
                "total": {"type": "number"},
                "lin": {"type": "number"},
                "pred": {"type": "number"},
                "recon": {"type": "number"},
                "weights": {"type": "number"},
                "seconds": {"type": "number"}
            }}),
        ),
        (
            "/letters/trajectory",
            "kdmp.Trajectory",
            json!({"type": "object", "properties": {
                "method": {"type": "string"},
                "letter": {"type": "string"},
                "train": {"type": "boolean"},
                "kind": {"type": "string", "enum": ["original", "single", "noisy"]},
                "index": {"type": "integer"},
                "x": num_array,
                "y": num_array,
                "points": {"type": "array", "items": {"type": "object", "properties": {
                    "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}
                }}}
            }}),
        ),
        (
            "/koopman/eigenvalues",
            "kdmp.Eigenvalues",
            json!({"type": "object", "properties": {
                "method": {"type": "string"},
                "letter": {"type": "string"},
                "stage": {"type": "string", "enum": ["before", "after"]},
                "policy": {"type": "string"},
                "re": num_array,
                "im": num_array,
                "abs": num_array,
                "spectral_radius": {"type": "number"}
            }}),
        ),
        (
            "/tables/table1",
            "kdmp.Table1",
            json!({"type": "object", "properties": {"rows": {"type": "array"}}}),
        ),
        (
            "/tables/metrics",
            "kdmp.MetricsTable",
            json!({"type": "object", "properties": {"rows": {"type": "array"}}}),
        ),
    ]
}

/// An open run log.
pub struct RunLog {
    writer: Option<mcap::Writer<BufWriter<File>>>,
    channels: BTreeMap<&'static str, u16>,
    sequence: u32,
    started: Instant,
    path: PathBuf,
    /// The file being written (`atomic_file::temp_path`), renamed to `path` by
    /// [`RunLog::finish`].
    tmp: PathBuf,
}

impl RunLog {
    /// Creates the MCAP file at `path` and registers every channel.
    pub fn create(path: &Path) -> anyhow::Result<Self> {
        let tmp = atomic_file::temp_path(path);
        let file = File::create(&tmp)
            .with_context(|| format!("cannot create the run log {}", tmp.display()))?;
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(256 * 1024))
            .profile("")
            .library("kdmp")
            .create(BufWriter::new(file))
            .with_context(|| format!("cannot start the MCAP log {}", path.display()))?;
        let mut channels = BTreeMap::new();
        for (topic, schema_name, schema) in channel_specs() {
            let schema_id = writer.add_schema(
                schema_name,
                "jsonschema",
                serde_json::to_string(&schema)?.as_bytes(),
            )?;
            let channel_id = writer.add_channel(schema_id, topic, "json", &BTreeMap::new())?;
            channels.insert(topic, channel_id);
        }
        Ok(Self {
            writer: Some(writer),
            channels,
            sequence: 0,
            started: Instant::now(),
            path: path.to_path_buf(),
            tmp,
        })
    }

    /// Writes one JSON message on `topic` (which must be one of [`channel_specs`]).
    pub fn write(&mut self, topic: &str, message: &impl Serialize) -> anyhow::Result<()> {
        let channel_id = *self
            .channels
            .get(topic)
            .with_context(|| format!("run log has no channel {topic}"))?;
        let data = serde_json::to_vec(message)?;
        let now = self.started.elapsed().as_nanos() as u64;
        self.sequence += 1;
        let writer = self
            .writer
            .as_mut()
            .context("the run log is already finished")?;
        writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id,
                sequence: self.sequence,
                log_time: now,
                publish_time: now,
            },
            &data,
        )?;
        Ok(())
    }

    /// Writes a trajectory `traj` (rows = dimensions, columns = samples; the first two rows are
    /// drawn as `x` and `y`).
    pub fn trajectory(
        &mut self,
        method: &str,
        letter: &str,
        train: bool,
        kind: &str,
        index: usize,
        traj: MatRef<'_, f64>,
    ) -> anyhow::Result<()> {
        let row = |i: usize| -> Vec<f64> { (0..traj.ncols()).map(|j| traj[(i, j)]).collect() };
        let (x, y) = (row(0), row(1));
        let points: Vec<_> = x
            .iter()
            .zip(&y)
            .map(|(x, y)| json!({"x": x, "y": y, "z": 0.0}))
            .collect();
        self.write(
            "/letters/trajectory",
            &json!({
                "method": method, "letter": letter, "train": train, "kind": kind,
                "index": index, "x": x, "y": y, "points": points
            }),
        )
    }

    /// Closes the log: writes the summary and index records, syncs the file and renames it to
    /// its final name (atomic: a reader never sees a log without its summary).
    pub fn finish(&mut self) -> anyhow::Result<()> {
        if let Some(mut writer) = self.writer.take() {
            let context = || format!("cannot finish the run log {}", self.path.display());
            writer.finish().with_context(context)?;
            let file = writer
                .into_inner()
                .into_inner()
                .map_err(std::io::IntoInnerError::into_error)
                .with_context(context)?;
            file.sync_all().with_context(context)?;
            std::fs::rename(&self.tmp, &self.path).with_context(context)?;
        }
        Ok(())
    }
}

impl Drop for RunLog {
    fn drop(&mut self) {
        let _ = self.finish();
    }
}

/// The message count per topic of an MCAP file, read back with the mcap crate.
pub fn message_counts(path: &Path) -> anyhow::Result<BTreeMap<String, usize>> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut counts = BTreeMap::new();
    for message in mcap::MessageStream::new(&bytes)? {
        let message = message?;
        *counts.entry(message.channel.topic.clone()).or_insert(0) += 1;
    }
    Ok(counts)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_and_reads_back_every_channel() {
        let dir = std::env::temp_dir().join(format!("kdmp-runlog-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("run.mcap");
        let mut log = RunLog::create(&path).unwrap();
        log.write(
            "/config",
            &json!({"git_revision": "abc", "seed": 1, "config": {}}),
        )
        .unwrap();
        for epoch in 0..3 {
            log.write("/train/loss", &json!({"epoch": epoch, "total": 1.0}))
                .unwrap();
        }
        log.trajectory(
            "aDMD",
            "Angle",
            true,
            "original",
            0,
            faer::mat![[0.0, 1.0], [1.0, 0.0]].as_ref(),
        )
        .unwrap();
        assert!(log.write("/no/such/topic", &json!({})).is_err());
        log.finish().unwrap();
        let counts = message_counts(&path).unwrap();
        assert_eq!(counts["/config"], 1);
        assert_eq!(counts["/train/loss"], 3);
        assert_eq!(counts["/letters/trajectory"], 1);
        let bytes = std::fs::read(&path).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert_eq!(summary.channels.len(), channel_specs().len());
        for channel in summary.channels.values() {
            let schema = channel.schema.as_ref().unwrap();
            assert_eq!(schema.encoding, "jsonschema");
            assert_eq!(channel.message_encoding, "json");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
