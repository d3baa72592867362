//! `sff_twin recover`: completes a recording that was not finished (the node was killed, the
//! machine lost power, the disk filled) into a file every MCAP reader accepts, and says what
//! was kept and what was lost.

use std::path::PathBuf;

use crate::ros::record::recover::{RecoverOptions, recover};

/// Arguments of `sff_twin recover`.
#[derive(Debug, Clone, clap::Args)]
pub struct RecoverArgs {
    /// The recording as it was left.
    #[arg(value_name = "IN.mcap")]
    pub input: PathBuf,
    /// The complete file to write (default: IN with `.recovered` before its extension).
    /// IN itself is never changed.
    #[arg(value_name = "OUT.mcap")]
    pub output: Option<PathBuf>,
    /// Replace OUT if it exists.
    #[arg(long)]
    pub overwrite: bool,
    /// Print the report as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Runs `sff_twin recover`: writes the complete file and prints what it kept and lost.
///
/// # Errors
/// [`crate::Error::Usage`] when OUT is IN or exists (without `--overwrite`), or IN is not an
/// MCAP file; [`crate::Error::Io`] when a file cannot be read or written.
pub fn run(args: &RecoverArgs) -> crate::Result<()> {
    let mut opts = RecoverOptions::new(&args.input, args.output.clone());
    opts.overwrite = args.overwrite;
    let r = recover(&opts)?;
    if args.json {
        let text = serde_json::to_string(&r)
            .map_err(|e| crate::Error::Usage(format!("recover: report as JSON: {e}")))?;
        println!("{text}");
    } else {
        print!("{}", r.report());
    }
    Ok(())
}
