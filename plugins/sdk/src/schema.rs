//! The configuration keys a plugin declares: what `servoscore plugins check` prints, and what a
//! plugin author documents in one place instead of only in prose.
//!
//! A plugin declares them by overriding `config_schema` of its construction trait
//! ([`InstrumentPlugin`](crate::guest::InstrumentPlugin), …). The declaration is informational:
//! the plugin's own `Config` (with `#[serde(deny_unknown_fields)]`) stays what accepts or refuses
//! a key, and the checker tries each declared default against it, so the two cannot drift apart
//! unnoticed.
//!
//! Across the C ABI the schema travels as JSON through the descriptor's optional
//! `config_schema` function ([`crate::abi::PluginDescriptor::config_schema`]), which libraries
//! built before it existed do not have: the engine then says "not declared".

use serde::{Deserialize, Serialize};

/// One key of a plugin's configuration table.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConfigKey {
    /// The key as written in the rig's `[….config]` table.
    pub name: String,
    /// The TOML type(s) it takes, in words: `"integer"`, `"number"`, `"string"`, `"boolean"`,
    /// `"table"`, `"array"`, or alternatives such as `"string or integer"`.
    pub kind: String,
    /// Its default as TOML value text (`"25"`, `"\"c5\""`), or `None` when the key is required or
    /// has no single default.
    #[serde(default)]
    pub default: Option<String>,
    /// What it means, with its unit and range.
    #[serde(default)]
    pub help: String,
}

impl ConfigKey {
    /// A key without a default.
    pub fn new(name: impl Into<String>, kind: impl Into<String>, help: impl Into<String>) -> Self {
        ConfigKey {
            name: name.into(),
            kind: kind.into(),
            default: None,
            help: help.into(),
        }
    }

    /// The same key with a default (TOML value text).
    pub fn with_default(mut self, default: impl Into<String>) -> Self {
        self.default = Some(default.into());
        self
    }
}
