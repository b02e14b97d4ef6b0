//! `supervisor top`: a terminal dashboard of a running stack (attached to its live view,
//! `supervisor run --live`) or of a recording (`--from run.mcap`), in the spirit of `dora top`
//! and cu-consolemon. It is a separate process and a client of the live view: it never touches a
//! loop. `--print` renders one screen as text (ratatui's TestBackend) instead of a terminal.

pub mod model;
pub mod view;

use std::time::{Duration, Instant};

use ratatui::Terminal;
use ratatui::backend::TestBackend;

use crate::ToolError;
use crate::foxglove_client::{Client, Received};
pub use model::Dashboard;

/// What a `--print` size that [`parse_size`] refuses is told.
pub const SIZE_USAGE: &str = "--print: a size is COLUMNSxLINES, 20x10 to 1000x1000 (e.g. 120x40)";

/// `COLUMNSxLINES` (a `--print` size), each within 20..=1000 / 10..=1000; None for anything else.
pub fn parse_size(s: &str) -> Option<(u16, u16)> {
    let (w, h) = s.split_once('x')?;
    let (w, h): (u16, u16) = (w.parse().ok()?, h.parse().ok()?);
    ((20..=1000).contains(&w) && (10..=1000).contains(&h)).then_some((w, h))
}

/// The screen of `d` at `width` x `height`, as text (one line per row, trailing spaces cut).
pub fn render_text(d: &Dashboard, width: u16, height: u16) -> String {
    draw_text(width, height, |f| view::draw(f, d))
}

/// What `draw` draws on a screen of `width` x `height`, as text (one line per row, trailing spaces
/// cut): `top --print`'s and `fleet --print`'s.
pub fn draw_text(width: u16, height: u16, draw: impl FnOnce(&mut ratatui::Frame)) -> String {
    let mut t = Terminal::new(TestBackend::new(width, height)).expect("a test backend");
    let _ = t.draw(draw);
    let buf = t.backend().buffer();
    let mut s = String::new();
    for y in 0..height {
        let row: String = (0..width).map(|x| buf[(x, y)].symbol()).collect();
        s += row.trim_end();
        s.push('\n');
    }
    s
}

/// The dashboard at the end of a recording (run.mcap's bytes), read with the mcap crate's
/// streaming reader (so a recording cut by a crash reads to its last complete chunk).
pub fn replay(bytes: &[u8], source: &str) -> Result<Dashboard, ToolError> {
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(ToolError::NotRecording {
            path: source.to_string(),
        });
    }
    let mut d = Dashboard::new(source);
    let stream = mcap::MessageStream::new(bytes).map_err(|e| ToolError::Recording {
        path: source.to_string(),
        source: e,
    })?;
    let mut decoders = std::collections::BTreeMap::new();
    for m in stream {
        let Ok(m) = m else { break };
        let decoder = decoders
            .entry(m.channel.id)
            .or_insert_with(|| report_format::Decoder::for_channel(&m.channel).ok());
        if let Some(v) = decoder.as_ref().and_then(|de| de.decode(&m.data)) {
            d.on_message(&m.channel.topic, &v);
        }
    }
    d.end();
    Ok(d)
}

/// The dashboard of the stack whose live view is at `addr`, after `for_at_most` (or once the run
/// ends), without a terminal.
pub fn snapshot(addr: &str, for_at_most: Duration) -> Result<Dashboard, ToolError> {
    let mut c = Client::connect(addr, Duration::from_millis(100))?;
    let mut d = Dashboard::new(&format!("ws://{addr}"));
    let t0 = Instant::now();
    while t0.elapsed() < for_at_most {
        if !feed(&mut c, &mut d) {
            break;
        }
    }
    Ok(d)
}

/// One read of the client into the dashboard; false once the stream ended.
fn feed(c: &mut Client, d: &mut Dashboard) -> bool {
    match c.read() {
        Received::Message(topic, _, v) => d.on_message(&topic, &v),
        Received::Closed => {
            d.end();
            return false;
        }
        Received::Control(v) => d.on_control(&v),
        Received::Nothing => {}
    }
    true
}

/// The live dashboard on this terminal until `q` (or Esc, or Ctrl-C); redrawn 10 times a second.
pub fn attach(addr: &str) -> Result<(), ToolError> {
    use ratatui::crossterm::event::{self, Event, KeyCode, KeyModifiers};
    let mut c = Client::connect(addr, Duration::from_millis(20))?;
    let mut d = Dashboard::new(&format!("ws://{addr}"));
    let mut terminal = ratatui::init();
    let result = loop {
        let until = Instant::now() + Duration::from_millis(100);
        while !d.ended && Instant::now() < until {
            feed(&mut c, &mut d);
        }
        if let Err(e) = terminal.draw(|f| view::draw(f, &d)) {
            break Err(ToolError::Terminal(e));
        }
        let wait = if d.ended { 100 } else { 0 };
        if event::poll(Duration::from_millis(wait)).unwrap_or(false)
            && let Ok(Event::Key(k)) = event::read()
        {
            let ctrl_c =
                k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL);
            if matches!(k.code, KeyCode::Char('q') | KeyCode::Esc) || ctrl_c {
                break Ok(());
            }
        }
    };
    ratatui::restore();
    result
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn a_screen_shows_the_counts_the_estimates_and_the_signals_against_their_limits() {
        let mut d = Dashboard::new("test");
        d.on_message(
            "/plant/state",
            &json!({"mode": "Running", "missed_commands": 17,
                                               "overruns": 4}),
        );
        d.on_message(
            "/estimator/impedance",
            &json!({"stiffness_estimate": [0.819, 0.747],
                                                       "damping_estimate": [0.587, 0.1]}),
        );
        d.on_message(
            "/controller/command",
            &json!({"adaptive_gain": [0.743, 0.0],
                                                      "tde_error": [0.25, -0.5]}),
        );
        d.on_message("/supervisor/status", &json!({"armed_s": 12.5, "stalls": 2,
            "limits": {"tde_error": 2.5, "adaptive_gain": 9.5},
            "latency_interval": {"plant_wake_latency": {"count": 1000, "min_ns": 1, "p50_ns": 19_100,
                "p90_ns": 1, "p99_ns": 31_700, "p99_9_ns": 94_100, "p99_99_ns": 1, "max_ns": 150_100}}}));
        let s = render_text(&d, 120, 40);
        for want in [
            "missed commands 17",
            "plant overruns 4",
            "host stalls 2",
            "k_hat [0.819, 0.747]",
            "W_11 0.743 / 9.500",
            "|eps_2| 0.500 / 2.500",
            "plant_wake_latency",
            "31.7",
            "12.5 s armed",
        ] {
            assert!(s.contains(want), "'{want}' not on the screen:\n{s}");
        }
    }
}
