//! Writing results: a trajectory as CSV, JSON or MCAP (by extension), written atomically
//! ([`kdmp_model::write_atomic`]: a temporary file in the same directory, then a rename).

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::Path;

use kdmp_model::{write_atomic, Error as ModelError, Trajectory};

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

/// The bytes of `traj` in `format`.
///
/// # Errors
/// [`kdmp_model::Error::Write`] if the MCAP writer fails (in memory, so only on a library bug).
pub fn trajectory_bytes(traj: &Trajectory, format: Format, path: &Path) -> Result<Vec<u8>> {
    let n = traj.dim();
    let sample = |j: usize| -> Vec<f64> { (0..n).map(|i| traj.x[(i, j)]).collect() };
    match format {
        Format::Csv => {
            let mut s = String::from("t");
            for c in &traj.columns {
                s.push(',');
                s.push_str(c);
            }
            s.push('\n');
            for j in 0..traj.len() {
                s.push_str(&traj.t[j].to_string());
                for v in sample(j) {
                    s.push(',');
                    s.push_str(&v.to_string());
                }
                s.push('\n');
            }
            Ok(s.into_bytes())
        }
        Format::Json => {
            let x: Vec<Vec<f64>> = (0..traj.len()).map(sample).collect();
            let v = serde_json::json!({
                "name": traj.name, "dt": traj.dt, "columns": traj.columns, "t": traj.t, "x": x
            });
            Ok(serde_json::to_vec_pretty(&v).expect("JSON serialises"))
        }
        Format::Mcap => mcap_bytes(traj, path).map_err(|e| {
            ModelError::Write {
                file: path.to_path_buf(),
                source: std::io::Error::other(e.to_string()),
            }
            .into()
        }),
    }
}

fn mcap_bytes(traj: &Trajectory, path: &Path) -> std::result::Result<Vec<u8>, mcap::McapError> {
    let _ = path;
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("")
        .library("kdmp")
        .create(Cursor::new(Vec::new()))?;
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
    for j in 0..traj.len() {
        let x: Vec<f64> = (0..traj.dim()).map(|i| traj.x[(i, j)]).collect();
        let data = serde_json::to_vec(&serde_json::json!({"t": traj.t[j], "x": x}))
            .expect("message serialises");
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
    Ok(w.into_inner().into_inner())
}

/// Writes `traj` to `path` atomically in the format of its extension.
///
/// # Errors
/// [`kdmp_model::Error::Usage`] for an unknown extension, [`kdmp_model::Error::Write`].
pub fn write_trajectory(path: &Path, traj: &Trajectory) -> Result<()> {
    let format = Format::of(path)?;
    Ok(write_atomic(path, &trajectory_bytes(traj, format, path)?)?)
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

    #[test]
    fn unknown_output_extension_is_a_usage_error() {
        let e = write_trajectory(Path::new("out.txt"), &traj()).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().contains(".txt"));
    }
}
