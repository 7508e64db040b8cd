//! kdmp's task runner, after the cargo-xtask pattern: `cargo xtask <task>`.
//!
//! Tasks:
//! - `fetch-data`: fetch the LASA Handwriting dataset into the cache and verify every file.
//! - `pedmd-table`: the polynomial eDMD (n = 3, 4) rows of the paper's Table 1 under `docs/protocol.md`.
//! - `train`: train aDMD on the protocol's training letters and report its errors.
//! - `reproduce-table`: the main job (the paper's Tables 1 and 2 beside its own numbers).
//! - `study`: the generalisation study of aDMD on the unseen letters (docs/generalisation.md).
//!
//! Run without a task, it prints the list of tasks.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::{Parser, Subcommand};

use xtask::{pedmd_table, reproduce, study, train};

/// kdmp's task runner.
#[derive(Parser)]
#[command(
    name = "cargo xtask",
    about = "kdmp's task runner",
    arg_required_else_help = true
)]
struct Cli {
    #[command(subcommand)]
    task: Task,
}

#[derive(Subcommand)]
enum Task {
    /// Fetch the LASA Handwriting dataset (30 .mat files) into the cache and verify their SHA-256 sums.
    FetchData {
        /// Cache directory (default: $KDMP_DATA_DIR, else datasets/lasa/ in the workspace).
        #[arg(long)]
        dir: Option<PathBuf>,
    },
    /// Polynomial eDMD (degrees 3 and 4) on the 26 single-stroke letters under the default protocol.
    PedmdTable {
        /// Directory to write the table to (Markdown and JSON); printed only when absent.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Train aDMD on the protocol's training letters and report its errors.
    Train(train::TrainArgs),
    /// The main job: the paper's Table 1 and Table 2 beside its own numbers, plots and an MCAP log.
    ReproduceTable(reproduce::ReproduceArgs),
    /// The generalisation study: aDMD on the unseen letters, one option changed at a time.
    Study(study::StudyArgs),
    /// Check a reproduce-table output directory: every output present, and aDMD below pEDMD n=3
    /// on the training letters (CI's comparison).
    CheckResults {
        /// The run directory (default: target/reproduce-table-quick).
        dir: Option<PathBuf>,
    },
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.task {
        Task::FetchData { dir } => fetch_data(dir),
        Task::PedmdTable { out } => pedmd_table::run(out),
        Task::Train(args) => train::run(args),
        Task::ReproduceTable(args) => reproduce::run(args),
        Task::Study(args) => study::run(args),
        Task::CheckResults { dir } => {
            reproduce::check_results(&dir.unwrap_or_else(|| {
                reproduce::workspace_root().join("target/reproduce-table-quick")
            }))
        }
    }
}

fn fetch_data(dir: Option<PathBuf>) -> anyhow::Result<()> {
    let started = Instant::now();
    let lasa = match dir {
        Some(dir) => lasa::Lasa::open(&dir),
        None => lasa::Lasa::open_default(),
    }
    .context("could not fetch the LASA dataset")?;
    let shapes = lasa
        .single_stroke()
        .context("could not read the LASA files")?;
    println!(
        "LASA Handwriting dataset ready in {} ({} single-stroke shapes of {} files, verified) in {:.2} s",
        lasa.dir().display(),
        shapes.len(),
        lasa::SHAPE_NAMES.len(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
