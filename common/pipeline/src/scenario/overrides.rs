//! `--set KEY=VALUE`: a dotted key and a TOML value (or a bare word), applied to the parsed
//! table before it is deserialised.

use toml::{Table, Value};

use super::schema::describe;

/// One `--set KEY=VALUE`.
pub(super) struct Override {
    /// The argument as given.
    pub(super) arg: String,
    key: String,
    path: Vec<String>,
    value: Value,
}

impl Override {
    pub(super) fn parse(arg: &str) -> Result<Override, String> {
        let Some((key, value)) = arg.split_once('=') else {
            return Err("expected KEY=VALUE, e.g. --set camera.zeta=0.8".to_owned());
        };
        let key = key.trim();
        if key.is_empty() {
            return Err("the KEY before '=' is empty".to_owned());
        }
        let path: Vec<String> = key.split('.').map(|s| s.trim().to_owned()).collect();
        let valid_segment = |s: &String| {
            !s.is_empty()
                && s.chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        };
        if !path.iter().all(valid_segment) {
            return Err(format!(
                "\"{key}\" is not a dotted key (names of letters, digits, '_' and '-' joined \
                 by '.')"
            ));
        }
        let value = value.trim();
        if value.is_empty() {
            return Err("the VALUE after '=' is empty (write \"\" for an empty string)".to_owned());
        }
        let value = match value.parse::<Value>() {
            Ok(v) => v,
            // Quoted strings, arrays and inline tables must be valid TOML; anything else that
            // is not a TOML value is a bare word, taken as a string.
            Err(e) if value.starts_with(['[', '{', '"', '\'']) => {
                return Err(format!(
                    "\"{value}\" is not a valid TOML value: {}",
                    e.message()
                ));
            }
            Err(_) => Value::String(value.to_owned()),
        };
        Ok(Override {
            arg: arg.to_owned(),
            key: path.join("."),
            path,
            value,
        })
    }

    /// Sets the value, creating missing intermediate tables.
    pub(super) fn apply(&self, table: &mut Table) -> Result<(), String> {
        let (last, parents) = self
            .path
            .split_last()
            .expect("a key has one segment at least");
        let mut t = table;
        for (i, seg) in parents.iter().enumerate() {
            t = match t
                .entry(seg.clone())
                .or_insert_with(|| Value::Table(Table::new()))
            {
                Value::Table(inner) => inner,
                other => {
                    return Err(format!(
                        "{} is {}, not a table",
                        self.path[..=i].join("."),
                        describe(other)
                    ));
                }
            };
        }
        t.insert(last.clone(), self.value.clone());
        Ok(())
    }

    /// Whether this override set `key` or a table containing it, or created `key` as a table.
    pub(super) fn touches(&self, key: &str) -> bool {
        let within = |long: &str, short: &str| {
            long.strip_prefix(short)
                .is_some_and(|rest| rest.is_empty() || rest.starts_with('.'))
        };
        !key.is_empty() && (within(key, &self.key) || within(&self.key, key))
    }
}
