//! The fleet's table, drawn with ratatui (a terminal, or `--print`'s text).

use ratatui::Frame;
use ratatui::layout::Constraint;
use ratatui::style::{Modifier, Style};
use ratatui::widgets::{Block, Borders, Cell, Row as TableRow, Table};

use super::model::{Fleet, Row};

const HEADER: [&str; 10] = [
    "robot",
    "run",
    "preset",
    "state",
    "status age",
    "rate",
    "missed",
    "worst wake",
    "last safe stop",
    "gaps",
];

fn opt<T: std::fmt::Display>(v: Option<T>, unit: &str) -> String {
    v.map_or("-".into(), |v| format!("{v}{unit}"))
}

/// The cells of one row.
pub fn cells(r: &Row) -> [String; 10] {
    let gaps = match r.gaps.as_slice() {
        [] => "none".to_string(),
        g => {
            let longest = g.iter().map(|x| x.1).fold(0.0, f64::max);
            format!("{} (longest {longest:.1} s)", g.len())
        }
    };
    let mut state = r.state_name().to_string();
    if r.bridge_pids.len() > 1 {
        state += &format!(" (bridge restarted {}x)", r.bridge_pids.len() - 1);
    }
    if !r.authenticated {
        state += " (unauthenticated)";
    }
    if r.unreadable > 0 {
        state += &format!(" ({} unreadable)", r.unreadable);
    }
    [
        r.robot.clone(),
        r.run.clone(),
        r.preset.clone().unwrap_or_else(|| "-".into()),
        state,
        opt(r.status_age_s.map(|a| format!("{a:.1}")), " s"),
        opt(r.rate_hz, " Hz"),
        opt(r.missed_commands, ""),
        opt(r.worst_wake_us.map(|w| format!("{w:.1}")), " us"),
        r.safe_stop.clone().unwrap_or_else(|| "-".into()),
        gaps,
    ]
}

pub fn draw(f: &mut Frame, fleet: &Fleet) {
    draw_selected(f, fleet, None);
}

/// The table with row `selected` (in robot and run order) highlighted.
pub fn draw_selected(f: &mut Frame, fleet: &Fleet, selected: Option<usize>) {
    let rows = fleet.rows.values().enumerate().map(|(i, r)| {
        let row = TableRow::new(cells(r).map(Cell::from));
        match selected == Some(i) {
            true => row.style(Style::default().add_modifier(Modifier::REVERSED)),
            false => row,
        }
    });
    let widths = [
        Constraint::Length(12),
        Constraint::Length(16),
        Constraint::Length(8),
        Constraint::Length(30),
        Constraint::Length(10),
        Constraint::Length(8),
        Constraint::Length(7),
        Constraint::Length(11),
        Constraint::Min(16),
        Constraint::Length(20),
    ];
    let title = format!(
        " fleet: {} run(s), {}{} (up/down, Enter: its dashboard, Esc: back, q quits) ",
        fleet.rows.len(),
        if fleet.authenticated {
            "authenticated (mutual TLS, access control)"
        } else {
            "NOT authenticated: any row could be forged"
        },
        if fleet.foreign > 0 {
            format!(", {} foreign samples", fleet.foreign)
        } else {
            String::new()
        }
    );
    let t = Table::new(rows, widths)
        .header(TableRow::new(HEADER).style(Style::default().add_modifier(Modifier::BOLD)))
        .block(Block::default().borders(Borders::ALL).title(title));
    f.render_widget(t, f.area());
}

/// The table as text, `width` columns wide (one line per row).
pub fn render_text(fleet: &Fleet, width: u16) -> String {
    let height = (fleet.rows.len() as u16).saturating_add(4).min(1000);
    stack_tools::top::draw_text(width, height, |f| draw(f, fleet))
}
