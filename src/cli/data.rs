//! `hoi-gpu data ...`: dataset commands.

use super::omomo;

#[derive(clap::Subcommand)]
pub enum DataCommand {
    /// Import OMOMO sequences (npz files from tools/omomo_to_npz.py) into a dataset folder.
    ImportOmomo(omomo::ImportOmomoArgs),
}

pub fn run(c: DataCommand) -> anyhow::Result<()> {
    match c {
        DataCommand::ImportOmomo(a) => omomo::import_omomo(a),
    }
}
