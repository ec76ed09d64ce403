//! The `granpile` binary: parses the command line and reports errors as `error: <field>: <message>` (exit 2
//! for bad input, 1 for I/O), an interrupted run as `interrupted: <where it stopped, what it kept, how to
//! continue>` (exit 130).

use clap::Parser;

use granpile::app::cli::{self, Cli};
use granpile::error::Error;

fn main() {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        // A bad value of a flag in our one-line form; usage errors, help and version as clap words them.
        Err(e) => match cli::value_error(&e) {
            Some(line) => {
                eprintln!("error: {line}");
                std::process::exit(2);
            }
            None => e.exit(),
        },
    };
    if let Err(e) = cli::execute(cli) {
        match &e {
            Error::Interrupted { .. } => eprintln!("{e}"),
            _ => eprintln!("error: {e}"),
        }
        std::process::exit(e.exit_code());
    }
}
