//! `chainrig`: parse the command line and dispatch it (`cli`).

#![deny(unsafe_code)]

use clap::Parser;

mod cli;

fn main() -> anyhow::Result<()> {
    cli::run(cli::Cli::parse())
}
