//! Writing results: a trajectory as CSV, JSON or MCAP (by extension), streamed to a temporary
//! file and renamed ([`kdmp_model::write_atomic_with`]): memory does not grow with the file
//! beyond the trajectory itself, and a crash leaves the old file or none.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use kdmp_model::{write_atomic_with, Trajectory};
use serde::ser::{Serialize, SerializeStruct, Serializer};

use crate::input::extension;
use crate::{Error, Result};

/// MCAP topic of a written trajectory.
pub const TRAJECTORY_TOPIC: &str = "/kdmp/trajectory";

/// Output format of a trajectory, from the file extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// `t,<columns>` then one sample per line.
    Csv,
    /// `{"name", "dt", "columns", "t": [..], "x": [[..], ..]}` (one inner array per sample).
    Json,
    /// One channel [`TRAJECTORY_TOPIC`], JSON schema, one message `{t, x: [..]}` per sample,
    /// log time = `t` (shifted to start at 0 if negative), in nanoseconds.
    Mcap,
}

impl Format {
    /// The format of `path` (`.csv`, `.json`, `.mcap`).
    ///
    /// # Errors
    /// [`kdmp_model::Error::Usage`] for any other extension.
    pub fn of(path: &Path) -> Result<Self> {
        match extension(path).as_str() {
            "csv" => Ok(Format::Csv),
            "json" => Ok(Format::Json),
            "mcap" => Ok(Format::Mcap),
            other => Err(Error::usage(format!(
                "{}: unknown output format `.{other}`: expected .csv, .json or .mcap",
                path.display()
            ))),
        }
    }
}

/// Writes `traj` in `format` to `w`, sample by sample (nothing but the output buffer is held).
///
/// # Errors
/// I/O errors of `w`; the MCAP writer's as [`std::io::Error::other`].
pub fn write_trajectory_to<W: Write + std::io::Seek>(
    w: &mut W,
    traj: &Trajectory,
    format: Format,
) -> std::io::Result<()> {
    match format {
        Format::Csv => write_csv(w, traj),
        Format::Json => serde_json::to_writer_pretty(&mut *w, &JsonTrajectory(traj))
            .map_err(std::io::Error::from),
        Format::Mcap => write_mcap(w, traj).map_err(|e| match e {
            mcap::McapError::Io(e) => e,
            e => std::io::Error::other(e.to_string()),
        }),
    }
}

/// `t,<columns>`, then one line per sample (`f64` `Display`: the shortest text that reads back
/// the same value).
fn write_csv<W: Write>(w: &mut W, traj: &Trajectory) -> std::io::Result<()> {
    w.write_all(b"t")?;
    for c in &traj.columns {
        write!(w, ",{c}")?;
    }
    w.write_all(b"\n")?;
    for j in 0..traj.len() {
        write!(w, "{}", traj.t[j])?;
        for i in 0..traj.dim() {
            write!(w, ",{}", traj.x[(i, j)])?;
        }
        w.write_all(b"\n")?;
    }
    Ok(())
}

/// The JSON document `{"columns", "dt", "name", "t", "x": [[..], ..]}` (keys in sorted order, as
/// `serde_json::Value` writes them), serialised sample by sample.
struct JsonTrajectory<'a>(&'a Trajectory);

/// Sample `j` of a trajectory as a JSON array.
struct JsonSample<'a>(&'a Trajectory, usize);

/// Every sample of a trajectory as a JSON array of arrays.
struct JsonSamples<'a>(&'a Trajectory);

impl Serialize for JsonSample<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.collect_seq((0..self.0.dim()).map(|i| self.0.x[(i, self.1)]))
    }
}

impl Serialize for JsonSamples<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.collect_seq((0..self.0.len()).map(|j| JsonSample(self.0, j)))
    }
}

impl Serialize for JsonTrajectory<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        let t = self.0;
        let mut st = s.serialize_struct("Trajectory", 5)?;
        st.serialize_field("columns", &t.columns)?;
        st.serialize_field("dt", &t.dt)?;
        st.serialize_field("name", &t.name)?;
        st.serialize_field("t", &t.t)?;
        st.serialize_field("x", &JsonSamples(t))?;
        st.end()
    }
}

fn write_mcap<W: Write + std::io::Seek>(
    out: &mut W,
    traj: &Trajectory,
) -> std::result::Result<(), mcap::McapError> {
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("")
        .library("kdmp")
        .create(out)?;
    let schema = serde_json::json!({
        "type": "object",
        "title": "kdmp.TrajectorySample",
        "properties": {
            "t": {"type": "number", "description": "time, seconds"},
            "x": {"type": "array", "items": {"type": "number"},
                  "description": format!("state: {}", traj.columns.join(", "))}
        }
    });
    let schema_id = w.add_schema(
        "kdmp.TrajectorySample",
        "jsonschema",
        serde_json::to_string(&schema)
            .expect("schema serialises")
            .as_bytes(),
    )?;
    let mut metadata = BTreeMap::new();
    metadata.insert("name".to_string(), traj.name.clone());
    metadata.insert("columns".to_string(), traj.columns.join(","));
    let channel = w.add_channel(schema_id, TRAJECTORY_TOPIC, "json", &metadata)?;
    let t0 = traj.t.first().copied().unwrap_or(0.0).min(0.0);
    let mut data = Vec::new();
    for j in 0..traj.len() {
        data.clear();
        serde_json::to_writer(&mut data, &McapSample(traj, j)).expect("message serialises");
        let ns = ((traj.t[j] - t0) * 1e9).round() as u64;
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel,
                sequence: j as u32,
                log_time: ns,
                publish_time: ns,
            },
            &data,
        )?;
    }
    w.finish()?;
    Ok(())
}

/// One MCAP message, `{"t": .., "x": [..]}`.
struct McapSample<'a>(&'a Trajectory, usize);

impl Serialize for McapSample<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        let mut st = s.serialize_struct("Sample", 2)?;
        st.serialize_field("t", &self.0.t[self.1])?;
        st.serialize_field("x", &JsonSample(self.0, self.1))?;
        st.end()
    }
}

/// Writes `traj` to `path` atomically in the format of its extension, streamed
/// ([`write_trajectory_to`] into [`kdmp_model::write_atomic_with`]'s temporary file).
///
/// # Errors
/// [`kdmp_model::Error::Usage`] for an unknown extension, [`kdmp_model::Error::Write`].
pub fn write_trajectory(path: &Path, traj: &Trajectory) -> Result<()> {
    let format = Format::of(path)?;
    Ok(write_atomic_with(path, |w: &mut BufWriter<File>| {
        write_trajectory_to(w, traj, format)
    })?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::{read_trajectory, InputOptions};
    use faer::Mat;

    fn traj() -> Trajectory {
        Trajectory {
            name: "d".into(),
            columns: vec!["q1".into(), "q2".into(), "q3".into()],
            t: vec![0.0, 0.5, 1.0, 1.5],
            dt: 0.5,
            x: Mat::from_fn(3, 4, |i, j| (i * 10 + j) as f64 + 0.25),
        }
    }

    #[test]
    fn csv_and_mcap_round_trip_through_the_readers() {
        let dir = tempfile::tempdir().unwrap();
        let t = traj();
        let csv = dir.path().join("a.csv");
        write_trajectory(&csv, &t).unwrap();
        let back = read_trajectory(&csv, &InputOptions::default()).unwrap();
        assert_eq!(back.x, t.x);
        assert_eq!(back.columns, t.columns);
        let mc = dir.path().join("a.mcap");
        write_trajectory(&mc, &t).unwrap();
        let opts = InputOptions {
            channel: Some(TRAJECTORY_TOPIC.into()),
            ..InputOptions::default()
        };
        let back = read_trajectory(&mc, &opts).unwrap();
        assert_eq!(back.x, t.x);
        assert_eq!(back.t, t.t);
        let js = dir.path().join("a.json");
        write_trajectory(&js, &t).unwrap();
        let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&js).unwrap()).unwrap();
        assert_eq!(v["x"].as_array().unwrap().len(), 4);
        assert_eq!(v["x"][3][2], 23.25); // sample 3, dimension 2: 2 * 10 + 3 + 0.25
    }

    /// The streamed JSON and MCAP messages are byte for byte what `serde_json::Value` wrote
    /// before streaming (the same file for the same trajectory).
    #[test]
    fn streamed_json_equals_the_value_document() {
        let t = traj();
        let sample = |j: usize| -> Vec<f64> { (0..t.dim()).map(|i| t.x[(i, j)]).collect() };
        let x: Vec<Vec<f64>> = (0..t.len()).map(sample).collect();
        let v = serde_json::json!({
            "name": t.name, "dt": t.dt, "columns": t.columns, "t": t.t, "x": x
        });
        let mut streamed = std::io::Cursor::new(Vec::new());
        write_trajectory_to(&mut streamed, &t, Format::Json).unwrap();
        assert_eq!(
            streamed.into_inner(),
            serde_json::to_vec_pretty(&v).unwrap()
        );
        let msg = serde_json::to_vec(&serde_json::json!({"t": t.t[2], "x": sample(2)})).unwrap();
        assert_eq!(serde_json::to_vec(&McapSample(&t, 2)).unwrap(), msg);
    }

    #[test]
    fn unknown_output_extension_is_a_usage_error() {
        let e = write_trajectory(Path::new("out.txt"), &traj()).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().contains(".txt"));
    }
}
