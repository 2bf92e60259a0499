//! Subcommands, one module each.

mod bench;
mod ingest;
mod library;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "imaginarium",
    version,
    about = "Vision-guided 3D scene layouts from an asset library"
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Read an asset library (asset.json sidecars or a catalog CSV) into a normalised catalog.
    Ingest(ingest::Args),
    /// Benchmarks (medians over runs); see docs/benchmarks.md.
    #[command(subcommand)]
    Bench(bench::Command),
    /// The built-in asset library: generate it, or draw a contact sheet of a catalog.
    #[command(subcommand)]
    Library(library::Command),
}

pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Ingest(a) => ingest::run(a),
        Command::Library(c) => library::run(c),
        Command::Bench(c) => bench::run(c),
    }
}
