//! Drawing the recording app: a pure function of the app state onto a ratatui frame.
//! Left: a fluoroscopy-like view (x', z') in braille — vessel outline, catheter and guidewire,
//! both tips, tip trail and target. Right: the side panel with the episode's numbers, a wall
//! force indicator and the key map.

use ratatui::Frame;
use ratatui::layout::{Constraint, Direction, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::canvas::{Canvas, Line as CLine, Points};
use ratatui::widgets::{Block, Borders, Gauge, Paragraph, Wrap};

use crate::sim::DeviceId;

use super::app::{App, KEY_MAP};
use super::session::Outcome;

/// The smallest terminal the app draws in (columns, rows).
pub const MIN_SIZE: (u16, u16) = (80, 24);

/// Tip force shown as a full indicator (N): the vessel-rupture figure of the paper's 2026
/// follow-up (TD-MPC2 vs SAC), 1.5 N.
const FORCE_FULL_SCALE_N: f64 = 1.5;

/// Draws the whole app.
pub fn ui(frame: &mut Frame, app: &App) {
    let area = frame.area();
    if area.width < MIN_SIZE.0 || area.height < MIN_SIZE.1 {
        let msg = format!(
            "terminal too small: mtnav record needs {}×{}, this one is {}×{}. Enlarge it (Q quits).",
            MIN_SIZE.0, MIN_SIZE.1, area.width, area.height
        );
        frame.render_widget(Paragraph::new(msg).wrap(Wrap { trim: true }), area);
        return;
    }
    let cols = Layout::default()
        .direction(Direction::Horizontal)
        .constraints([Constraint::Min(40), Constraint::Length(38)])
        .split(area);
    draw_view(frame, app, cols[0]);
    draw_panel(frame, app, cols[1]);
}

fn draw_view(frame: &mut Frame, app: &App, area: Rect) {
    let env = app.session.env();
    let anatomy = env.anatomy();
    let f = &anatomy.fluoro;
    let b = anatomy.projected_bounds();
    // Square braille dots: a cell is ~2 dots wide and 4 high, about twice as high as wide.
    let inner_w = area.width.saturating_sub(2).max(1) as f64;
    let inner_h = area.height.saturating_sub(2).max(1) as f64;
    let (mut x0, mut x1, mut y0, mut y1) = (b.min[0], b.max[0], b.min[1], b.max[1]);
    let want = (inner_w * 2.0) / (inner_h * 4.0);
    let (w, h) = (x1 - x0, y1 - y0);
    if w / h < want {
        let grow = (h * want - w) / 2.0;
        x0 -= grow;
        x1 += grow;
    } else {
        let grow = (w / want - h) / 2.0;
        y0 -= grow;
        y1 += grow;
    }
    let sim = env.sim();
    let device = |d: DeviceId| -> Vec<[f64; 2]> {
        sim.device_points(d).iter().map(|p| f.project(p)).collect()
    };
    let wire = device(DeviceId::Guidewire);
    let cath = device(DeviceId::Catheter);
    let target = f.project(&env.target_point());
    let trail: Vec<(f64, f64)> = app
        .session
        .trail()
        .iter()
        .map(|t| (t[0][0], t[0][1]))
        .collect();
    let title = format!(" fluoroscopy (x', z') — target {} ", app.session.target());
    let canvas = Canvas::default()
        .block(Block::default().borders(Borders::ALL).title(title))
        .marker(Marker::Braille)
        .x_bounds([x0, x1])
        .y_bounds([y0, y1])
        .paint(move |ctx| {
            // Vessel outline: both walls of every branch (centreline ± radius, in the image).
            for br in &anatomy.branches {
                let pts: Vec<[f64; 2]> = br.points.iter().map(|p| f.project(p)).collect();
                for k in 0..pts.len().saturating_sub(1) {
                    let (a, c) = (pts[k], pts[k + 1]);
                    let (dx, dz) = (c[0] - a[0], c[1] - a[1]);
                    let l = (dx * dx + dz * dz).sqrt().max(1e-9);
                    let (nx, nz) = (-dz / l, dx / l);
                    for s in [-1.0, 1.0] {
                        let (ra, rc) = (br.radii[k] * s, br.radii[k + 1] * s);
                        ctx.draw(&CLine {
                            x1: a[0] + nx * ra,
                            y1: a[1] + nz * ra,
                            x2: c[0] + nx * rc,
                            y2: c[1] + nz * rc,
                            color: Color::DarkGray,
                        });
                    }
                }
            }
            ctx.layer();
            ctx.draw(&Points {
                coords: &trail,
                color: Color::Cyan,
            });
            for (pts, color) in [(&cath, Color::Red), (&wire, Color::LightBlue)] {
                for k in 0..pts.len().saturating_sub(1) {
                    ctx.draw(&CLine {
                        x1: pts[k][0],
                        y1: pts[k][1],
                        x2: pts[k + 1][0],
                        y2: pts[k + 1][1],
                        color,
                    });
                }
            }
            ctx.layer();
            if let (Some(w), Some(c)) = (wire.last(), cath.last()) {
                ctx.print(
                    w[0],
                    w[1],
                    Span::styled("●", Style::default().fg(Color::LightBlue)),
                );
                ctx.print(
                    c[0],
                    c[1],
                    Span::styled("●", Style::default().fg(Color::Red)),
                );
            }
            ctx.print(
                target[0],
                target[1],
                Span::styled(
                    "✕",
                    Style::default()
                        .fg(Color::Yellow)
                        .add_modifier(Modifier::BOLD),
                ),
            );
        });
    frame.render_widget(canvas, area);
}

fn draw_panel(frame: &mut Frame, app: &App, area: Rect) {
    let env = app.session.env();
    let sim = env.sim();
    let info = env.info();
    let rows = Layout::default()
        .direction(Direction::Vertical)
        .constraints([
            Constraint::Length(14),
            Constraint::Length(3),
            Constraint::Min(6),
        ])
        .split(area);
    let tip = sim.tip(DeviceId::Guidewire);
    let straight = (tip - env.target_point()).norm();
    let status = match (app.session.outcome(), app.paused) {
        (Some(Outcome::Reached), _) => "TARGET REACHED".to_string(),
        (Some(Outcome::Timeout), _) => "TIMEOUT".to_string(),
        (Some(Outcome::SimError(_)), _) => "SIM ERROR".to_string(),
        (None, true) => "PAUSED".to_string(),
        (None, false) => "recording".to_string(),
    };
    let dev = |d: DeviceId| {
        format!(
            "{:>6.1} mm  {:>7.1}°",
            sim.inserted(d),
            sim.rotation(d).to_degrees()
        )
    };
    let lines = vec![
        Line::from(vec![
            Span::styled(
                format!("branch {}", app.session.branch().to_uppercase()),
                Style::default().add_modifier(Modifier::BOLD),
            ),
            Span::raw(format!("  ({})", app.session.demonstrator())),
        ]),
        Line::from(format!("target  {}", app.session.target())),
        Line::from(format!(
            "step    {} / {}",
            info.steps,
            env.config().max_steps
        )),
        Line::from(format!("time    {:.1} s", sim.time())),
        Line::from("inserted / rotation:"),
        Line::from(format!(" wire  {}", dev(DeviceId::Guidewire))),
        Line::from(format!(" cath  {}", dev(DeviceId::Catheter))),
        Line::from(format!("to target: path {:.1} mm", info.path_length_mm)),
        Line::from(format!("           straight {:.1} mm", straight)),
        Line::from(format!("action  {}", app.action().name())),
        Line::from(format!("kept    {} / {}", app.kept, app.goal)),
        Line::from(Span::styled(
            status,
            Style::default()
                .fg(Color::Yellow)
                .add_modifier(Modifier::BOLD),
        )),
    ];
    frame.render_widget(
        Paragraph::new(lines).block(
            Block::default()
                .borders(Borders::ALL)
                .title(" mtnav record "),
        ),
        rows[0],
    );
    let forces = sim.contact_forces();
    let force = forces.max_tip();
    let gauge = Gauge::default()
        .block(Block::default().borders(Borders::ALL).title(" tip force "))
        .gauge_style(Style::default().fg(if force > 0.5 {
            Color::Red
        } else {
            Color::Green
        }))
        .ratio((force / FORCE_FULL_SCALE_N).clamp(0.0, 1.0))
        .label(format!("{force:.3} N  (whole wall {:.3} N)", forces.total));
    frame.render_widget(gauge, rows[1]);
    let mut keys: Vec<Line> = KEY_MAP
        .iter()
        .map(|(k, v)| Line::from(format!("{k:<6} {v}")))
        .collect();
    keys.push(Line::from(""));
    keys.push(Line::from(Span::styled(
        app.message.clone(),
        Style::default().fg(Color::Cyan),
    )));
    frame.render_widget(
        Paragraph::new(keys)
            .wrap(Wrap { trim: true })
            .block(Block::default().borders(Borders::ALL).title(" keys ")),
        rows[2],
    );
}
