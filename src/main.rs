//! The `granpile` binary: parses the command line and reports errors as `error: <field>: <message>`.

use clap::Parser;

fn main() {
    let cli = granpile::app::cli::Cli::parse();
    if let Err(e) = granpile::app::cli::execute(cli) {
        eprintln!("error: {e}");
        std::process::exit(e.exit_code());
    }
}
