//! `imaginarium schema`: the JSON Schemas of asset.json, layout.json and job messages, generated
//! from the types (what `docs/schemas/` holds).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use imaginarium_shared::contracts::json_schemas;

#[derive(clap::Args)]
pub struct Args {
    /// Write each schema into this folder (created) instead of printing them.
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    for (name, schema) in json_schemas() {
        let text = serde_json::to_string_pretty(&schema)? + "\n";
        match &a.out {
            Some(dir) => {
                std::fs::create_dir_all(dir).with_context(|| dir.display().to_string())?;
                let path = dir.join(name);
                std::fs::write(&path, text).with_context(|| path.display().to_string())?;
                println!("{}", path.display());
            }
            None => println!("{text}"),
        }
    }
    Ok(ExitCode::SUCCESS)
}
