//! The `clickbait-ground` subcommands, one module each; errors get their
//! context here (anyhow), the library's stay typed.

pub mod export;
