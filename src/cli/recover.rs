//! `chainrig recover`: a damaged recording rewritten into a valid one.

use std::path::PathBuf;

use anyhow::Result;

use chainrig::io::recover;

#[derive(clap::Args)]
pub struct Args {
    input: PathBuf,
    output: PathBuf,
}

pub fn run(args: Args) -> Result<()> {
    let Args { input, output } = args;

    let r = recover::recover(&input, &output)?;
    if let Some(t) = &r.read.truncated {
        eprintln!("{}: {}", input.display(), t.message);
    }
    for s in &r.read.skipped {
        eprintln!(
            "{}: skipped at byte {}: {}",
            input.display(),
            s.at_byte,
            s.reason
        );
    }
    eprintln!(
        "wrote {}: {} frames, {} JSON messages, {} attachments, {} metadata{}",
        output.display(),
        r.frames,
        r.json_messages,
        r.attachments,
        r.metadata,
        if r.dropped_other > 0 {
            format!("; {} messages of unknown schemas dropped", r.dropped_other)
        } else {
            String::new()
        }
    );
    Ok(())
}
