//! `supervisor print-config --comments`: the configuration as TOML with every table and field
//! preceded by its documentation, from one source: the doc comments of the config structs, read
//! through their JSON Schema (`schemars`), and each physical field's unit and range from
//! `ranges.rs`, the table that validates them. A field without either says it has no unit. The
//! comments are TOML comments: the text parses back to the same config.

use serde_json::Value;

use crate::Config;

/// A schema node's `$ref`, an `Option`'s `anyOf [T, null]` or an array's `items`, resolved to the
/// node that describes the value's own fields.
fn resolve<'a>(root: &'a Value, node: &'a Value) -> &'a Value {
    if let Some(r) = node.get("$ref").and_then(Value::as_str) {
        let name = r.rsplit('/').next().unwrap_or_default();
        return root
            .get("$defs")
            .and_then(|d| d.get(name))
            .map_or(node, |n| resolve(root, n));
    }
    for key in ["anyOf", "oneOf"] {
        if let Some(alts) = node.get(key).and_then(Value::as_array)
            && let Some(n) = alts.iter().find(|a| a.get("type") != Some(&"null".into()))
        {
            return resolve(root, n);
        }
    }
    if let Some(items) = node.get("items") {
        return resolve(root, items);
    }
    node
}

/// The description of the field at `path` (table names, then the key), if it has one.
fn describe(root: &Value, path: &[&str]) -> Option<String> {
    let mut node = root;
    let mut desc = None;
    for seg in path {
        let field = resolve(root, node).get("properties")?.get(*seg)?;
        desc = field
            .get("description")
            .or_else(|| resolve(root, field).get("description"))
            .and_then(Value::as_str)
            .map(str::to_string);
        node = field;
    }
    desc
}

/// The unit a field's name carries (`period_us`), for fields outside the physical ranges.
fn unit_of_name(key: &str) -> Option<&'static str> {
    [
        ("_us", "us"),
        ("_ms", "ms"),
        ("_ns", "ns"),
        ("_s", "s"),
        ("_hz", "Hz"),
    ]
    .iter()
    .find(|(suffix, _)| key.ends_with(suffix))
    .map(|(_, u)| *u)
}

/// `text` as `# ` lines of at most 100 characters, indented like TOML's tables are not.
fn comment(out: &mut String, text: &str) {
    for para in text.split("\n\n") {
        let mut line = String::from("#");
        for word in para.split_whitespace() {
            if line.len() + 1 + word.len() > 100 && line.len() > 1 {
                out.push_str(&line);
                out.push('\n');
                line = String::from("#");
            }
            line.push(' ');
            line.push_str(word);
        }
        out.push_str(&line);
        out.push('\n');
    }
}

impl Config {
    /// The configuration as commented TOML (see the module's doc).
    pub fn to_commented_toml(&self) -> String {
        let schema = serde_json::to_value(schemars::schema_for!(Config)).unwrap_or_default();
        let ranges = self.physical_ranges();
        let range_of = |field: &str| {
            ranges
                .iter()
                .find(|(f, ..)| f.split('[').next() == Some(field))
                .map(|(_, _, lo, hi, unit)| (*lo, *hi, *unit))
        };
        let mut out = String::new();
        let mut table: Vec<String> = Vec::new();
        for line in self.to_toml().lines() {
            let header = line.trim_start_matches('[').trim_end_matches(']');
            if line.starts_with('[') {
                table = header.split('.').map(str::to_string).collect();
                let path: Vec<&str> = table.iter().map(String::as_str).collect();
                out.push('\n');
                if let Some(d) = describe(&schema, &path) {
                    comment(&mut out, &d);
                }
            } else if let Some((key, _)) = line.split_once(" = ") {
                let mut path: Vec<&str> = table.iter().map(String::as_str).collect();
                path.push(key.trim());
                if let Some(d) = describe(&schema, &path) {
                    comment(&mut out, &d);
                }
                let field = path.join(".");
                let unit = match range_of(&field) {
                    Some((lo, hi, unit)) => format!("# unit: {unit}; range: {lo} to {hi}"),
                    None => match unit_of_name(key.trim()) {
                        Some(u) => format!("# unit: {u}"),
                        None => "# unit: none".to_string(),
                    },
                };
                out.push_str(&unit);
                out.push('\n');
            } else if line.is_empty() {
                continue;
            }
            out.push_str(line);
            out.push('\n');
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use crate::{Config, Preset};

    #[test]
    fn the_commented_config_parses_back_and_every_field_has_its_unit_and_words() {
        for preset in [
            Preset::Default,
            Preset::Paper,
            Preset::Paper10k,
            Preset::Vertical,
        ] {
            let cfg = Config::preset(preset);
            let text = cfg.to_commented_toml();
            let back: Config = toml::from_str(&text).unwrap_or_else(|e| panic!("{e}\n{text}"));
            assert_eq!(back, cfg, "{preset:?}");
            let lines: Vec<&str> = text.lines().collect();
            for (i, l) in lines.iter().enumerate() {
                if !l.starts_with('#') && l.contains(" = ") {
                    assert!(
                        i > 0 && lines[i - 1].starts_with("# unit: "),
                        "{l}: no unit line"
                    );
                }
            }
            assert!(
                text.contains("# unit: N m; range: 0 to 100000\ntorque_limit = "),
                "{text}"
            );
            assert!(text.contains("# unit: us\nperiod_us = "), "{text}");
        }
        let text = Config::preset(Preset::Default).to_commented_toml();
        assert!(
            text.contains("# Plant and controller period T = L, in microseconds."),
            "{text}"
        );
    }
}
