//! The servoscore score grammar.
//!
//! `score.pest` beside this crate's manifest is the one and only grammar of the score language;
//! this crate only derives the pest parser from it. The engine's `syntax` module turns the pest
//! pairs into a typed syntax tree with diagnostics: read that next.

#[derive(pest_derive::Parser)]
#[grammar = "../score.pest"]
pub struct ScoreParser;

pub use pest::Parser;
pub use pest::iterators::{Pair, Pairs};
