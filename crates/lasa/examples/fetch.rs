//! Opens (and on first use fetches) the LASA cache and prints what happened.
//!
//! `cargo run -p lasa --example fetch [DIR]` (default: `$KDMP_DATA_DIR`, else
//! `<workspace>/datasets/lasa`).

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::env::args_os()
        .nth(1)
        .map(std::path::PathBuf::from)
        .unwrap_or_else(lasa::default_dir);
    let lasa = lasa::Lasa::open(&dir)?;
    println!("{}", lasa.fetch_report());
    let shapes = lasa.all()?;
    let demos: usize = shapes.iter().map(|s| s.demos.len()).sum();
    println!("read {} shapes, {demos} demonstrations", shapes.len());
    Ok(())
}
