//! The dashboard's screen (ratatui): the run's state, each process's loop rate, state, pid, CPU and
//! memory, the counts, the latency
//! percentiles of the newest second, the trigger signals against their limits, the newest events.

use ratatui::Frame;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::Line;
use ratatui::widgets::{Block, Borders, Gauge, List, ListItem, Paragraph, Row, Table};

use super::model::{Dashboard, EVENTS_KEPT};

/// Draws `d` over the whole frame.
pub fn draw(f: &mut Frame, d: &Dashboard) {
    // The processes' rows: the three loops at least, and the supervisor.
    let others = (d.status.processes.keys()).filter(|p| !d.loops.contains_key(*p));
    let rows = (d.loops.len().max(3) + others.count().max(1)) as u16;
    let [head, top, mid, bottom] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Length(rows + 3),
        Constraint::Min(8),
        Constraint::Length(EVENTS_KEPT as u16 + 2),
    ])
    .areas(f.area());
    let state_style = if d.run_state.starts_with("SAFE STOP") {
        Style::default().fg(Color::Red).add_modifier(Modifier::BOLD)
    } else {
        Style::default().add_modifier(Modifier::BOLD)
    };
    let header = Line::styled(
        format!(
            "robot-stack top  {}  {}  {:.1} s armed  ({} messages; q quits)",
            d.source, d.run_state, d.status.armed_s, d.messages
        ),
        state_style,
    );
    f.render_widget(Paragraph::new(header), head);
    let [loops, counts] =
        Layout::horizontal([Constraint::Percentage(62), Constraint::Percentage(38)]).areas(top);
    f.render_widget(loops_table(d), loops);
    f.render_widget(counts_text(d), counts);
    let [latency, signals] =
        Layout::horizontal([Constraint::Percentage(55), Constraint::Percentage(45)]).areas(mid);
    f.render_widget(latency_table(d), latency);
    draw_signals(f, d, signals);
    f.render_widget(events_list(d), bottom);
}

fn boxed(title: &str) -> Block<'_> {
    Block::default().borders(Borders::ALL).title(title)
}

/// Each process: its loop's rate, state and policy (from its heartbeats), and its pid, CPU and
/// memory (from the status; a process that is not running has none). The supervisor has no
/// heartbeat: its row is its usage alone.
fn loops_table(d: &Dashboard) -> Table<'_> {
    let usage = |p: &str| {
        d.status
            .processes
            .get(p)
            .map_or(["-".into(), "-".into(), "-".into()], |u| {
                [
                    u.pid.to_string(),
                    format!("{:.1}", u.cpu_percent),
                    format!("{:.1}", u.rss_mib),
                ]
            })
    };
    let beating = d.loops.iter().map(|(p, r)| {
        let [pid, cpu, rss] = usage(p);
        let policy = if r.fifo { "FIFO" } else { "normal" };
        let rate = format!("{:.0}", r.rate_hz);
        [p.clone(), rate, d.state_of(r), policy.into(), pid, cpu, rss]
    });
    let others = (d.status.processes.keys())
        .filter(|p| !d.loops.contains_key(*p))
        .map(|p| {
            let [pid, cpu, rss] = usage(p);
            [p.clone(), "-".into(), "-".into(), "-".into(), pid, cpu, rss]
        });
    let rows = beating.chain(others).map(Row::new);
    let widths = [
        Constraint::Length(11),
        Constraint::Length(7),
        Constraint::Length(14),
        Constraint::Length(7),
        Constraint::Length(8),
        Constraint::Length(6),
        Constraint::Length(7),
    ];
    let head = [
        "process", "rate Hz", "state", "policy", "pid", "CPU %", "RSS MiB",
    ];
    Table::new(rows, widths)
        .header(Row::new(head).style(bold()))
        .block(boxed("processes"))
}

fn bold() -> Style {
    Style::default().add_modifier(Modifier::BOLD)
}

fn counts_text(d: &Dashboard) -> Paragraph<'_> {
    let lines = vec![
        Line::from(format!("missed commands {}", d.missed_commands)),
        Line::from(format!("plant overruns {}", d.overruns)),
        Line::from(format!("host stalls {}", d.status.stalls)),
        Line::from(format!(
            "worst wake so far {:.1} us",
            d.status.worst_wake_so_far_us
        )),
    ];
    Paragraph::new(lines).block(boxed("counts"))
}

fn latency_table(d: &Dashboard) -> Table<'_> {
    let us = |ns: u64| format!("{:.1}", ns as f64 / 1e3);
    let rows = d.status.latency_interval.iter().map(|(m, p)| {
        Row::new([
            m.clone(),
            us(p.p50_ns),
            us(p.p99_ns),
            us(p.p99_9_ns),
            us(p.max_ns),
        ])
    });
    let widths = [
        Constraint::Length(25),
        Constraint::Length(9),
        Constraint::Length(9),
        Constraint::Length(9),
        Constraint::Length(9),
    ];
    Table::new(rows, widths)
        .header(Row::new(["metric (us), last second", "p50", "p99", "p99.9", "max"]).style(bold()))
        .block(boxed("latency"))
}

/// The adaptive gains and TDE errors against their triggers' limits, and the estimates.
fn draw_signals(f: &mut Frame, d: &Dashboard, area: Rect) {
    let block = boxed("signals against their limits");
    let inner = block.inner(area);
    f.render_widget(block, area);
    let rows = Layout::vertical([Constraint::Length(1); 6]).split(inner);
    let gauge = |name: String, x: f64, limit: f64| {
        let ratio = if limit > 0.0 {
            (x.abs() / limit).min(1.0)
        } else {
            0.0
        };
        let color = if ratio >= 0.8 {
            Color::Red
        } else {
            Color::Green
        };
        Gauge::default()
            .ratio(ratio)
            .gauge_style(Style::default().fg(color))
            .label(format!("{name} {:.3} / {:.3}", x, limit))
    };
    for i in 0..2 {
        let w = gauge(
            format!("W_{}{}", i + 1, i + 1),
            d.adaptive_gain[i],
            d.status.limits.adaptive_gain,
        );
        f.render_widget(w, rows[i]);
        let tde = gauge(
            format!("|eps_{}|", i + 1),
            d.tde_error[i].abs(),
            d.status.limits.tde_error,
        );
        f.render_widget(tde, rows[2 + i]);
    }
    let (k, dd) = (d.stiffness_estimate, d.damping_estimate);
    let est = format!(
        "k_hat [{:.3}, {:.3}]  d_hat [{:.3}, {:.3}]",
        k[0], k[1], dd[0], dd[1]
    );
    f.render_widget(Paragraph::new(est), rows[4]);
    let wmax = d.adaptive_gain_max;
    let wmax = format!("W max so far [{:.3}, {:.3}]", wmax[0], wmax[1]);
    f.render_widget(Paragraph::new(wmax), rows[5]);
}

fn events_list(d: &Dashboard) -> List<'_> {
    let items = d.events.iter().map(|(level, m)| {
        let style = match level {
            4.. => Style::default().fg(Color::Red),
            3 => Style::default().fg(Color::Yellow),
            _ => Style::default(),
        };
        ListItem::new(Line::styled(m.clone(), style))
    });
    List::new(items).block(boxed("events"))
}
