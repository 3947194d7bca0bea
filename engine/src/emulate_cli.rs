//! `servoscore emulate`: a Dynamixel bus emulator on a pseudo-terminal. (Being written: issue 8.)

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;

#[derive(clap::Args)]
pub struct EmulateArgs {
    /// The rig whose servos to emulate.
    #[arg(long, value_name = "RIG")]
    pub rig: Option<PathBuf>,
}

pub fn emulate(args: EmulateArgs) -> Result<ExitCode> {
    let _ = args.rig;
    anyhow::bail!("the emulator is not built yet")
}
