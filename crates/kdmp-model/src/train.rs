//! Training into a model directory: the one implementation behind `kdmp train` and Python's
//! `kdmp.train`, which supply only their display and their stop signal.
//!
//! [`TrainSpec::open`] checks every demonstration (one state dimension, at least `d + 2`
//! samples), builds the run configuration ([`TrainSpec::config`] or the defaults, `epochs` and
//! `seed` overridden, `model.input_dim = n (d + 1)`), scales the demos together by their largest
//! absolute value and delay-embeds them, then either creates the directory's trainer (refusing a
//! directory that already holds a model: [`Error::ModelExists`]) or resumes its checkpoint
//! (refusing other demos, delays, subsampling or scale than the first run's:
//! [`Error::ResumeDiffers`]), and writes [`CONFIG_FILE`] and [`META_FILE`].
//! [`ModelTraining::run`] runs the epochs through `training::Trainer::run` with the caller's
//! observer (checkpoints every `checkpoint_every` epochs; on the observer's `Break` the checkpoint
//! of that epoch and [`TrainEnd::Stopped`]; at the end the final checkpoint and
//! `training::MODEL_FILE`, after which [`crate::Model::load`] reads the directory).

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use training::{EpochReport, RunConfig, RunSummary, Trainer, TrainingData, ValidRunConfig};

use crate::atomic::write_atomic;
use crate::dir::{
    check_length, config_error_line, embedded_values, too_large, DemoRecord, ModelMeta,
    CONFIG_FILE, MAX_EMBEDDED_VALUES, META_FILE, MODEL_FORMAT,
};
use crate::trajectory::Trajectory;
use crate::{Error, Result};

/// One training demonstration with the two names a front end gives it.
#[derive(Debug, Clone)]
pub struct TrainDemo {
    /// The demonstration, already subsampled by [`TrainSpec::subsample`].
    pub demo: Trajectory,
    /// How error messages name it (its file, or `demos[i]` for an array).
    pub file: PathBuf,
    /// How [`META_FILE`] records it ([`DemoRecord::path`]; compared on resume).
    pub recorded_as: String,
}

/// What to train into which model directory.
#[derive(Debug, Clone)]
pub struct TrainSpec {
    /// The demonstrations (at least one), all of one state dimension.
    pub demos: Vec<TrainDemo>,
    /// Delay coordinates `d`.
    pub delays: usize,
    /// The subsampling step the demos were taken with (recorded in [`META_FILE`]).
    pub subsample: usize,
    /// A run configuration file (TOML, every key of `training::RunConfig`); `None`: the defaults.
    pub config: Option<PathBuf>,
    /// Overrides the configuration's epoch budget (on resume: the total to reach).
    pub epochs: Option<usize>,
    /// Overrides the configuration's seed.
    pub seed: Option<u64>,
    /// The model directory.
    pub dir: PathBuf,
    /// Continue the run of the directory's checkpoint instead of starting one.
    pub resume: bool,
}

/// A model directory opened for training: its trainer, configuration and metadata, with
/// [`CONFIG_FILE`] and [`META_FILE`] written.
#[derive(Debug)]
pub struct ModelTraining {
    trainer: Trainer,
    config: ValidRunConfig,
    meta: ModelMeta,
    dir: PathBuf,
    replaced_input_dim: Option<usize>,
}

/// How [`ModelTraining::run`] ended.
#[derive(Debug, Clone, PartialEq)]
pub enum TrainEnd {
    /// Every epoch ran: the directory holds the final checkpoint and model.
    Finished(RunSummary),
    /// The observer stopped the run after `epoch`: `checkpoint` holds it (resume with
    /// [`TrainSpec::resume`]); there is no model file yet.
    Stopped {
        /// The last epoch completed.
        epoch: usize,
        /// The checkpoint written.
        checkpoint: PathBuf,
    },
}

impl TrainSpec {
    /// Checks the demos and the configuration, prepares the data and the trainer (new or resumed)
    /// and writes [`CONFIG_FILE`] and [`META_FILE`]; nothing is written if a check fails.
    ///
    /// ```
    /// use std::ops::ControlFlow;
    /// use kdmp_model::{Model, TrainDemo, TrainEnd, TrainSpec, Trajectory};
    /// let dir = tempfile::tempdir()?;
    /// let x = faer::Mat::from_fn(2, 30, |i, j| {
    ///     let s = j as f64 / 29.0;
    ///     (1.0 - s) * if i == 0 { (3.0 * s).cos() } else { (3.0 * s).sin() }
    /// });
    /// let demo = Trajectory { name: "spiral".into(), columns: vec!["x".into(), "y".into()],
    ///     t: (0..30).map(|j| j as f64 * 0.1).collect(), dt: 0.1, x };
    /// let mut run = training::RunConfig::default();
    /// (run.epochs, run.model.latent_dim, run.model.hidden) = (4, 4, vec![8]);
    /// let config = dir.path().join("run.toml");
    /// std::fs::write(&config, run.to_toml())?;
    /// let spec = TrainSpec {
    ///     demos: vec![TrainDemo { demo, file: "spiral.csv".into(), recorded_as: "spiral.csv".into() }],
    ///     delays: 4, subsample: 1, config: Some(config), epochs: None, seed: None,
    ///     dir: dir.path().join("model"), resume: false,
    /// };
    /// let mut training = spec.open()?;
    /// // The observer shows progress and may stop the run (a Ctrl-C flag, Python's signals).
    /// let end = training.run(&mut |report| {
    ///     println!("epoch {} loss {:.3e}", report.epoch, report.terms.total);
    ///     ControlFlow::Continue(())
    /// })?;
    /// assert!(matches!(end, TrainEnd::Finished(_)));
    /// let model = Model::load(&dir.path().join("model"))?;
    /// assert_eq!(model.meta.delays, 4);
    /// // The directory now holds a model: a second fresh run is refused.
    /// let again = TrainSpec { resume: false, ..spec }.open().unwrap_err();
    /// assert!(matches!(again, kdmp_model::Error::ModelExists { .. }));
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    ///
    /// # Errors
    /// [`Error::Usage`] for no demos; [`Error::DimMismatch`] / [`Error::TooShort`] naming the
    /// demo's file; [`Error::Read`] / [`Error::Input`] for the configuration file; an invalid
    /// configuration as [`Error::Input`] (naming the file) or [`Error::Usage`];
    /// [`Error::ModelExists`], [`Error::ResumeDiffers`], [`Error::ModelDir`] (resuming a
    /// directory without [`META_FILE`]), the trainer's errors and [`Error::Write`].
    pub fn open(&self) -> Result<ModelTraining> {
        let n = self.check_demos()?;
        let (config, replaced_input_dim) = self.run_config(n)?;
        let (data, meta) = self.training_data(n)?;
        let trainer = self.trainer(&config, data, &meta)?;
        write_model_files(&self.dir, &config, &meta)?;
        Ok(ModelTraining {
            trainer,
            config,
            meta,
            dir: self.dir.clone(),
            replaced_input_dim,
        })
    }

    /// Every demo of the first one's dimension and at least `d + 2` samples long; that dimension.
    fn check_demos(&self) -> Result<usize> {
        let first = self
            .demos
            .first()
            .ok_or_else(|| Error::usage("training needs at least one demonstration"))?;
        let n = first.demo.dim();
        let mut total = 0usize;
        for d in &self.demos {
            if d.demo.dim() != n {
                return Err(Error::DimMismatch {
                    file: d.file.clone(),
                    found: d.demo.dim(),
                    expected: n,
                    expected_from: first.file.display().to_string(),
                });
            }
            check_length(&d.file, &d.demo, self.delays, self.subsample)?;
            total = total.saturating_add(embedded_values(&d.demo, self.delays));
            if total > MAX_EMBEDDED_VALUES {
                let what = "the delay embeddings of the demos up to this one hold";
                return Err(too_large(&d.file, what, total, self.delays));
            }
        }
        Ok(n)
    }

    /// The run configuration with the overrides and `model.input_dim = n (d + 1)`, checked; and
    /// the configuration file's `model.input_dim` if that replaced it.
    fn run_config(&self, n: usize) -> Result<(ValidRunConfig, Option<usize>)> {
        let mut config = match &self.config {
            Some(path) => read_run_config(path)?,
            None => RunConfig::default(),
        };
        if let Some(e) = self.epochs {
            config.epochs = e;
        }
        if let Some(s) = self.seed {
            config.seed = s;
        }
        // Saturating: an absurd `delays` gives an `input_dim` that `check` refuses, naming it.
        let nd = n.saturating_mul(self.delays.saturating_add(1));
        let replaced = (self.config.is_some() && config.model.input_dim != nd)
            .then_some(config.model.input_dim);
        config.model.input_dim = nd;
        let config = config.check().map_err(|e| match &self.config {
            Some(p) => Error::input(p, e.to_string()),
            None => Error::usage(e.to_string()),
        })?;
        Ok((config, replaced))
    }

    /// The demos scaled together (by their largest absolute value) and delay-embedded, and the
    /// directory's metadata.
    fn training_data(&self, n: usize) -> Result<(TrainingData, ModelMeta)> {
        let views: Vec<_> = self.demos.iter().map(|d| d.demo.x.as_ref()).collect();
        let scaling = delay_coordinates::scale_by_max_abs(&views)
            .map_err(|e| Error::usage(format!("scaling the demos: {e}")))?;
        let scaled: Vec<_> = views.iter().map(|x| scaling.apply(*x)).collect();
        let named: Vec<(String, faer::MatRef<'_, f64>)> = self
            .demos
            .iter()
            .zip(&scaled)
            .map(|(d, x)| (d.demo.name.clone(), x.as_ref()))
            .collect();
        let data = TrainingData::from_trajectories(&named, self.delays)?;
        let first = &self.demos[0].demo;
        let meta = ModelMeta {
            format: MODEL_FORMAT.into(),
            state_dim: n,
            delays: self.delays,
            scale_factor: scaling.factor,
            scale_factor_bits: scaling.factor.to_bits(),
            subsample: self.subsample,
            dt: first.dt,
            columns: first.columns.clone(),
            demos: self
                .demos
                .iter()
                .map(|d| DemoRecord {
                    name: d.demo.name.clone(),
                    path: d.recorded_as.clone(),
                    samples: d.demo.len(),
                })
                .collect(),
        };
        Ok((data, meta))
    }

    /// The trainer: resumed from the directory's checkpoint (same demos, delays, subsampling and
    /// scale as the first run) or new (the directory holds no model).
    fn trainer(
        &self,
        config: &ValidRunConfig,
        data: TrainingData,
        meta: &ModelMeta,
    ) -> Result<Trainer> {
        let ck_path = self.dir.join(training::CHECKPOINT_FILE);
        if self.resume {
            let old = ModelMeta::read(&self.dir)?;
            let same = old.state_dim == meta.state_dim
                && old.delays == meta.delays
                && old.subsample == meta.subsample
                && old.scale_factor == meta.scale_factor
                && old.demos == meta.demos;
            if !same {
                return Err(Error::ResumeDiffers {
                    dir: self.dir.clone(),
                });
            }
            if !ck_path.exists() {
                return Err(Error::ModelDir {
                    dir: self.dir.clone(),
                    file: training::CHECKPOINT_FILE.into(),
                    what: "missing: there is no run to resume (train without --resume)".into(),
                });
            }
            Trainer::resume(config, data, &ck_path).map_err(resume_error)
        } else {
            if self.dir.join(META_FILE).exists() || ck_path.exists() {
                return Err(Error::ModelExists {
                    dir: self.dir.clone(),
                });
            }
            Ok(Trainer::new(config, data)?)
        }
    }
}

/// An error of reading the checkpoint to resume as this crate's: a corrupt weights file
/// ([`Error::Weights`], naming the file and the tensor) or an unreadable one ([`Error::Read`]) is
/// the caller's to fix, like a malformed or mismatching checkpoint (`training::Error`'s own).
fn resume_error(e: training::Error) -> Error {
    match e {
        training::Error::Autoencoder(a) => Error::Weights(a),
        training::Error::Io { path, source } => Error::Read { file: path, source },
        other => Error::Training(other),
    }
}

/// Reads a run configuration file (TOML).
///
/// # Errors
/// [`Error::Read`] if it cannot be read, [`Error::Input`] naming the line and key if it does
/// not parse.
pub fn read_run_config(path: &Path) -> Result<RunConfig> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Read {
        file: path.to_path_buf(),
        source,
    })?;
    RunConfig::from_toml(&text).map_err(|e| Error::input(path, config_error_line(&text, &e)))
}

/// The model directory with its configuration and metadata files.
fn write_model_files(dir: &Path, config: &ValidRunConfig, meta: &ModelMeta) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|source| Error::Write {
        file: dir.to_path_buf(),
        source,
    })?;
    write_atomic(&dir.join(CONFIG_FILE), config.to_toml().as_bytes())?;
    let json = serde_json::to_string_pretty(meta).map_err(|e| Error::usage(e.to_string()))?;
    write_atomic(&dir.join(META_FILE), json.as_bytes())
}

impl ModelTraining {
    /// Runs the epochs up to the configuration's budget with `observer` after each (see
    /// [`TrainSpec`]'s module doc for the files written).
    ///
    /// # Errors
    /// The trainer's errors (a non-finite loss or gradient keeps the last good checkpoint), I/O
    /// errors writing the checkpoint or the model.
    pub fn run(
        &mut self,
        observer: &mut dyn FnMut(&EpochReport) -> ControlFlow<()>,
    ) -> Result<TrainEnd> {
        let summary = self.trainer.run(Some(&self.dir), observer)?;
        Ok(if summary.stopped() {
            TrainEnd::Stopped {
                epoch: summary.final_epoch,
                checkpoint: self.dir.join(training::CHECKPOINT_FILE),
            }
        } else {
            TrainEnd::Finished(summary)
        })
    }

    /// The trainer (epoch, data, the model being trained, its clean loss).
    #[must_use]
    pub fn trainer(&self) -> &Trainer {
        &self.trainer
    }

    /// The checked run configuration (also in [`CONFIG_FILE`]).
    #[must_use]
    pub fn config(&self) -> &ValidRunConfig {
        &self.config
    }

    /// The metadata (also in [`META_FILE`]).
    #[must_use]
    pub fn meta(&self) -> &ModelMeta {
        &self.meta
    }

    /// The model directory.
    #[must_use]
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The configuration file's `model.input_dim` when it differed from `n (d + 1)` and was
    /// replaced by it (a front end may say so).
    #[must_use]
    pub fn replaced_input_dim(&self) -> Option<usize> {
        self.replaced_input_dim
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spiral(name: &str, turn: f64) -> TrainDemo {
        let x = faer::Mat::from_fn(2, 24, |i, j| {
            let s = j as f64 / 23.0;
            (1.0 - s)
                * if i == 0 {
                    (turn * s).cos()
                } else {
                    (turn * s).sin()
                }
        });
        TrainDemo {
            demo: Trajectory {
                name: name.into(),
                columns: vec!["x".into(), "y".into()],
                t: (0..24).map(|j| j as f64 * 0.1).collect(),
                dt: 0.1,
                x,
            },
            file: format!("{name}.csv").into(),
            recorded_as: format!("{name}.csv"),
        }
    }

    fn spec(dir: &Path, epochs: usize) -> TrainSpec {
        let mut run = RunConfig::default();
        (run.epochs, run.model.latent_dim, run.model.hidden) = (epochs, 4, vec![8]);
        run.checkpoint_every = 0;
        let config = dir.join("run.toml");
        std::fs::write(&config, run.to_toml()).expect("config written");
        TrainSpec {
            demos: vec![spiral("a", 3.0)],
            delays: 3,
            subsample: 1,
            config: Some(config),
            epochs: None,
            seed: None,
            dir: dir.join("model"),
            resume: false,
        }
    }

    /// A stop leaves the checkpoint of its epoch and no model; resuming it with other demos is
    /// refused naming the directory; with the same demos it finishes the model.
    #[test]
    fn a_stopped_run_resumes_only_with_the_same_demos() -> Result<()> {
        let tmp = tempfile::tempdir().expect("tempdir");
        let first = spec(tmp.path(), 4);
        let end = first.open()?.run(&mut |r| {
            if r.epoch == 2 {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        })?;
        let ck = first.dir.join(training::CHECKPOINT_FILE);
        assert_eq!(
            end,
            TrainEnd::Stopped {
                epoch: 2,
                checkpoint: ck.clone()
            }
        );
        assert!(ck.exists() && !first.dir.join(training::MODEL_FILE).exists());
        let other = TrainSpec {
            demos: vec![spiral("b", -2.0)],
            resume: true,
            ..first.clone()
        };
        let e = other.open().unwrap_err();
        assert!(
            matches!(&e, Error::ResumeDiffers { dir } if *dir == first.dir),
            "{e}"
        );
        assert!(e.is_caller_error());
        let again = TrainSpec {
            resume: true,
            ..first.clone()
        };
        let mut training = again.open()?;
        assert_eq!(training.trainer().epoch(), 2);
        let end = training.run(&mut |_| ControlFlow::Continue(()))?;
        assert!(
            matches!(end, TrainEnd::Finished(ref s) if s.final_epoch == 4),
            "{end:?}"
        );
        assert_eq!(crate::Model::load(&first.dir)?.meta.demos[0].path, "a.csv");
        Ok(())
    }

    /// Bad input is an error naming the demo, and writes nothing.
    #[test]
    fn bad_demos_are_refused_before_anything_is_written() {
        let tmp = tempfile::tempdir().expect("tempdir");
        let none = TrainSpec {
            demos: vec![],
            ..spec(tmp.path(), 1)
        };
        assert!(matches!(none.open().unwrap_err(), Error::Usage { .. }));
        let mut three = spiral("c", 1.0);
        three.demo.x = faer::Mat::zeros(3, 24);
        let mixed = TrainSpec {
            demos: vec![spiral("a", 3.0), three],
            ..spec(tmp.path(), 1)
        };
        let e = mixed.open().unwrap_err();
        assert_eq!(e.to_string(), "c.csv: state dimension 3, but a.csv has 2");
        assert!(!tmp.path().join("model").exists());
    }
}
