//! One module per subcommand: its clap arguments and its `run`.

pub mod ap;
pub mod bench;
pub mod detect;
pub mod inspect;
pub mod pretrain;
pub mod pretrain_segmenter;
pub mod scenario;
pub mod segment;
pub mod track;

/// Prints `value` as the single JSON object a `--json` command writes to stdout.
pub fn print_json(value: &serde_json::Value) -> anyhow::Result<()> {
    println!("{}", serde_json::to_string(value)?);
    Ok(())
}
