//! Config fuzzing: 10 000 generated configs and mutated TOML texts through parsing and validation.
//! Nothing panics, every rejection names the field (or, for broken TOML syntax, the line), and
//! every accepted config holds only numbers the code can hold.

use proptest::prelude::*;
use robot_config::units::ms_to_ticks;
use robot_config::{Config, LoadError, MAX_TIME_S, Preset};

/// Every dotted leaf path of a table, with its value.
fn leaves(prefix: &str, t: &toml::Table, out: &mut Vec<String>) {
    for (k, v) in t {
        let p = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(sub) => leaves(&p, sub, out),
            _ => out.push(p),
        }
    }
}

fn base_table(preset: Preset) -> toml::Table {
    toml::from_str(&Config::preset(preset).to_toml()).unwrap()
}

/// A hostile value: wrong types, huge, negative, non-finite, wrong-length arrays.
fn hostile_value() -> impl Strategy<Value = toml::Value> {
    prop_oneof![
        any::<i64>().prop_map(toml::Value::Integer),
        prop_oneof![
            Just(0i64),
            Just(-1),
            Just(u32::MAX as i64),
            Just(u32::MAX as i64 + 1),
            Just(i64::MAX),
            Just(1024),
            Just(5000),
            Just(100_000),
        ]
        .prop_map(toml::Value::Integer),
        prop_oneof![
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(-f64::INFINITY),
            Just(1e12),
            Just(1e308),
            Just(-1e-9),
            Just(0.0),
            Just(5e-324),
        ]
        .prop_map(toml::Value::Float),
        any::<f64>().prop_map(toml::Value::Float),
        any::<bool>().prop_map(toml::Value::Boolean),
        "[a-z-]{0,12}".prop_map(toml::Value::String),
        prop::collection::vec(any::<f64>(), 0..4)
            .prop_map(|v| toml::Value::Array(v.into_iter().map(toml::Value::Float).collect())),
    ]
}

fn set_path(t: &mut toml::Table, path: &str, v: toml::Value) {
    let mut parts = path.split('.').peekable();
    let mut cur = t;
    while let Some(p) = parts.next() {
        if parts.peek().is_none() {
            cur.insert(p.to_string(), v);
            return;
        }
        cur = match cur
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
        {
            toml::Value::Table(t) => t,
            _ => return,
        };
    }
}

/// The rejection names a field of the config (its dotted path or last key), or a TOML line.
fn names_a_field(e: &LoadError, paths: &[String]) -> bool {
    match e {
        LoadError::Invalid(c) => !c.field.is_empty() && e.to_string().contains(&c.field),
        LoadError::Parse { message, .. } => {
            message.contains("line ")
                // A misspelt key: the message names it, and the table it is in.
                || (message.contains("unknown field `") && message.contains("in `"))
                || paths.iter().any(|p| {
                    let last = p.rsplit('.').next().unwrap();
                    message.contains(&format!("`{p}`")) || message.contains(&format!("`{last}`"))
                })
                || message.contains("preset")
        }
        LoadError::Read { .. } => false,
    }
}

/// What an accepted config must hold: numbers the code can hold.
fn holds(c: &Config) {
    let period = c.timing.period_ns();
    assert!(ms_to_ticks(c.safety.command_timeout_ms, period) <= u32::MAX as u64);
    assert!(ms_to_ticks(c.safety.command_timeout_ms, period) >= 2);
    assert!(ms_to_ticks(c.safety.tde_window_ms, period) <= 10_000_000);
    assert!(c.safety.dump_cycles <= 100_000);
    assert!(c.safety.estimator_max_restarts <= 1000);
    assert!(
        c.timing.estimator_period_us as u64 * 2 <= c.safety.estimator_hang_timeout_ms as u64 * 1000
    );
    for f in &c.faults.inject {
        assert!(f.at_s.is_finite() && f.at_s <= MAX_TIME_S);
        if f.kind == robot_config::FaultKind::Steal {
            assert!(f.cpu.is_some_and(|c| c < 1024));
            assert!(
                f.for_s
                    .is_some_and(|d| d > 0.0 && d <= robot_config::MAX_STEAL_S)
            );
        }
    }
    for cpu in [
        c.realtime.plant_cpu,
        c.realtime.controller_cpu,
        c.realtime.estimator_cpu,
        c.realtime.monitor_cpu,
    ]
    .into_iter()
    .flatten()
    {
        assert!(cpu < 1024);
    }
}

fn check(text: &str, paths: &[String]) {
    match Config::from_preset_and_toml(Preset::Default, text, "fuzz.toml") {
        Ok(c) => {
            holds(&c);
            // A run of the config is checked too (the duration and the faults within it).
            let _ = c.validate_run(1.0);
        }
        Err(e) => assert!(
            names_a_field(&e, paths),
            "rejection names no field: {e}\n---\n{text}"
        ),
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 5_000, failure_persistence: None, ..ProptestConfig::default() })]

    /// 5 000 configs: the preset with 1 to 4 leaves replaced by hostile values (or a new key).
    #[test]
    fn generated_configs_never_panic_and_every_rejection_names_a_field(
        paper in any::<bool>(),
        edits in prop::collection::vec((any::<prop::sample::Index>(), hostile_value(), any::<bool>()), 1..5),
    ) {
        let preset = if paper { Preset::Paper } else { Preset::Default };
        let mut t = base_table(preset);
        let mut paths = Vec::new();
        leaves("", &t, &mut paths);
        for (i, v, new_key) in edits {
            let p = paths[i.index(paths.len())].clone();
            let p = if new_key { format!("{p}_x") } else { p };
            set_path(&mut t, &p, v);
            paths.push(p);
        }
        let text = toml::to_string(&t).unwrap_or_default();
        check(&text, &paths);
    }

    /// 5 000 TOML texts: the preset's text with bytes deleted, inserted or lines duplicated.
    #[test]
    fn mutated_toml_texts_never_panic_and_every_rejection_names_a_field_or_line(
        cuts in prop::collection::vec((any::<prop::sample::Index>(), 0..3usize, "[ -~\n]{0,3}"), 1..4),
    ) {
        let mut text = Config::preset(Preset::Default).to_toml();
        let mut paths = Vec::new();
        leaves("", &base_table(Preset::Default), &mut paths);
        for (at, delete, insert) in cuts {
            let mut i = at.index(text.len().max(1));
            while !text.is_char_boundary(i) { i -= 1; }
            let end = (i + delete).min(text.len());
            let end = (end..=text.len()).find(|e| text.is_char_boundary(*e)).unwrap();
            text.replace_range(i..end, &insert);
        }
        check(&text, &paths);
    }
}

#[test]
fn type_errors_and_bad_values_name_their_field() {
    for (text, field) in [
        ("[safety]\ntde_window_ms = -1\n", "tde_window_ms"),
        ("[safety]\ntde_window_ms = 4294967296\n", "tde_window_ms"),
        ("[controller]\nmu = \"x\"\n", "mu"),
        ("[controller]\nm_bar = [1.0]\n", "m_bar"),
        ("[realtime]\nplant_cpu = -3\n", "plant_cpu"),
        (
            "[safety]\ncommand_timeout_ms = 0\n",
            "safety.command_timeout_ms",
        ),
        ("[timing]\nperiod_us = 10\n", "timing.period_us"),
        ("[controller]\nmu = nan\n", "controller.mu"),
    ] {
        let e = Config::from_preset_and_toml(Preset::Default, text, "t.toml").unwrap_err();
        assert!(e.to_string().contains(field), "{field}: {e}");
    }
}
