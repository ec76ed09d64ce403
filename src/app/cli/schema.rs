//! `granpile schema`: the JSON Schema of a scenario kind, printed or written as `DIR/<kind>.schema.json`
//! (the shipped copies are docs/schema/; `granpile schema all --out docs/schema` regenerates them).

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use super::{check_output, say, OutputKind};
use crate::error::{Error, Result};
use crate::io::fsio;
use crate::scenario::schema;
use crate::scenario::Kind;

/// Which schema.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Which {
    /// A run scenario (`granpile run FILE`).
    Scenario,
    /// A deposition scenario (`granpile deposit --scenario FILE`).
    Deposition,
    /// A sweep file (`granpile sweep FILE`).
    Sweep,
    /// All three (needs --out).
    All,
}

/// `granpile schema`.
#[derive(Debug, Args)]
pub struct SchemaArgs {
    /// The kind of file.
    #[arg(value_enum)]
    pub kind: Which,
    /// Write `DIR/<kind>.schema.json` instead of printing.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// Runs `granpile schema`.
pub fn execute(a: SchemaArgs) -> Result<()> {
    let kinds: Vec<Kind> = match a.kind {
        Which::Scenario => vec![Kind::Run],
        Which::Deposition => vec![Kind::Deposition],
        Which::Sweep => vec![Kind::Sweep],
        Which::All => Kind::ALL.to_vec(),
    };
    let Some(dir) = &a.out else {
        if kinds.len() > 1 {
            return Err(Error::input(
                "--out",
                "`all` writes three files: give the folder, e.g. --out docs/schema",
            ));
        }
        say(&schema::text(kinds[0]));
        return Ok(());
    };
    check_output("--out", dir, OutputKind::Folder { what: "schemas" })?;
    let mut written = Vec::new();
    for k in kinds {
        let path = dir.join(schema::file_name(k));
        fsio::atomic_write(&path, schema::text(k).as_bytes())?;
        written.push(path.display().to_string());
    }
    say(&format!("wrote {}\n", written.join(", ")));
    Ok(())
}
