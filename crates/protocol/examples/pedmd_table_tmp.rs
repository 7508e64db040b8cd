//! Temporary driver for xtask/src/pedmd_table.rs until the lead wires it into xtask.
#[path = "../../../xtask/src/pedmd_table.rs"]
mod pedmd_table;
fn main() -> anyhow::Result<()> {
    pedmd_table::run(std::env::args().nth(1).map(Into::into))
}
