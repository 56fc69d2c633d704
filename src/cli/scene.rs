//! `covsim scene`: scene files.

use clap::Subcommand;

#[derive(Debug, Subcommand)]
pub enum SceneCommand {
    /// Print a complete scene file with every key documented, holding the defaults.
    Defaults,
}

pub fn run(cmd: &SceneCommand) -> anyhow::Result<()> {
    match cmd {
        SceneCommand::Defaults => {
            print!("{}", covsim::scene::defaults_toml());
            Ok(())
        }
    }
}
