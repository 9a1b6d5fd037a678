//! The recording app as a pure state machine: key events in, actions and state changes out;
//! no terminal here (see `terminal.rs` for the event loop, `ui.rs` for drawing).
//!
//! Keys (shown in the app and the README):
//!
//! | key | does |
//! |---|---|
//! | ↑ / ↓ | guidewire push / pull (40 mm/s) |
//! | ← / → | guidewire rotate − / + (180°/s) |
//! | W / S | catheter push / pull |
//! | A / D | catheter rotate − / + |
//! | space | pause / resume |
//! | R | restart this target (discard) |
//! | K or Enter | keep the demonstration, go to the next target |
//! | X | discard the demonstration, try this target again |
//! | Q, Esc, Ctrl-C | quit (a demonstration in progress is kept, marked incomplete) |
//!
//! Each control step (7.5 Hz) takes the keys held (or pressed since the last step, on
//! terminals that report no key releases) and maps them to one action of the 81-action
//! discrete set (`demo::action_set`): each axis at −1, 0 or +1 of its speed limit.

use crossterm::event::{KeyCode, KeyEvent, KeyEventKind, KeyModifiers};

use crate::demo::ActionId;

use super::session::{RecordError, Session};

/// The key map as (keys, meaning) rows, for the app and the README.
pub const KEY_MAP: &[(&str, &str)] = &[
    ("↑ ↓", "wire push / pull"),
    ("← →", "wire rotate − / +"),
    ("W S", "catheter push / pull"),
    ("A D", "catheter rotate − / +"),
    ("space", "pause"),
    ("R", "restart target"),
    ("K ⏎", "keep, next target"),
    ("X", "discard, retry"),
    ("Q Esc", "quit"),
];

/// Which axis a key drives and in which direction: (axis 0..4, level ±1). Axes follow the
/// env action order: guidewire translation, guidewire rotation, catheter translation,
/// catheter rotation.
fn axis_of(code: KeyCode) -> Option<(usize, i8)> {
    Some(match code {
        KeyCode::Up => (0, 1),
        KeyCode::Down => (0, -1),
        KeyCode::Right => (1, 1),
        KeyCode::Left => (1, -1),
        KeyCode::Char('w') | KeyCode::Char('W') => (2, 1),
        KeyCode::Char('s') | KeyCode::Char('S') => (2, -1),
        KeyCode::Char('d') | KeyCode::Char('D') => (3, 1),
        KeyCode::Char('a') | KeyCode::Char('A') => (3, -1),
        _ => return None,
    })
}

/// What the event loop should do after a key.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Command {
    None,
    Quit,
}

/// The app state.
pub struct App {
    pub session: Session,
    pub paused: bool,
    /// Current level per axis from the keys.
    held: [i8; 4],
    /// The terminal reports key releases: levels persist until release. Otherwise a key
    /// counts for the next control step only (terminal auto-repeat keeps it going).
    pub key_releases: bool,
    /// Status line (last event).
    pub message: String,
    /// Demonstrations kept in this session.
    pub kept: usize,
    /// How many to record before the app suggests quitting (the paper: 10 per branch).
    pub goal: usize,
}

impl App {
    pub fn new(session: Session, goal: usize) -> Self {
        App {
            session,
            paused: false,
            held: [0; 4],
            key_releases: false,
            message: "drive to the target: arrows = guidewire, W/A/S/D = catheter".into(),
            kept: 0,
            goal,
        }
    }

    /// The discrete action the held keys give.
    pub fn action(&self) -> ActionId {
        ActionId::from_levels(self.held).unwrap_or(crate::demo::ZERO_ACTION)
    }

    /// Applies one key event.
    pub fn on_key(&mut self, key: KeyEvent) -> Result<Command, RecordError> {
        if let Some((axis, level)) = axis_of(key.code) {
            match key.kind {
                KeyEventKind::Release => {
                    if self.held[axis] == level {
                        self.held[axis] = 0;
                    }
                }
                _ => self.held[axis] = level,
            }
            return Ok(Command::None);
        }
        if key.kind == KeyEventKind::Release {
            return Ok(Command::None);
        }
        let ctrl_c =
            key.modifiers.contains(KeyModifiers::CONTROL) && key.code == KeyCode::Char('c');
        match key.code {
            _ if ctrl_c => return Ok(Command::Quit),
            KeyCode::Char('q') | KeyCode::Char('Q') | KeyCode::Esc => return Ok(Command::Quit),
            KeyCode::Char(' ') => {
                self.paused = !self.paused;
                self.message = if self.paused { "paused" } else { "resumed" }.into();
            }
            KeyCode::Char('r') | KeyCode::Char('R') => {
                self.session.discard()?;
                self.held = [0; 4];
                self.message = format!("restarted target {}", self.session.target());
            }
            KeyCode::Char('x') | KeyCode::Char('X') => {
                self.session.discard()?;
                self.held = [0; 4];
                self.message = format!("discarded; again: target {}", self.session.target());
            }
            KeyCode::Char('k') | KeyCode::Char('K') | KeyCode::Enter => {
                if self.session.outcome().is_none() && self.session.env().info().steps == 0 {
                    self.message = "nothing to keep yet".into();
                } else {
                    let path = self.session.keep()?;
                    self.kept += 1;
                    self.held = [0; 4];
                    self.message = format!(
                        "kept {} ({}/{}); next target {}",
                        path.file_name()
                            .map(|n| n.to_string_lossy().into_owned())
                            .unwrap_or_default(),
                        self.kept,
                        self.goal,
                        self.session.target()
                    );
                }
            }
            _ => {}
        }
        Ok(Command::None)
    }

    /// One control step: steps the simulation with the held keys' action unless paused or
    /// the episode is over.
    pub fn tick(&mut self) -> Result<(), RecordError> {
        if self.paused || self.session.outcome().is_some() {
            return Ok(());
        }
        let id = self.action();
        self.session.step(id)?;
        if !self.key_releases {
            self.held = [0; 4];
        }
        if let Some(o) = self.session.outcome() {
            self.message = match o {
                super::session::Outcome::Reached => "target reached: K keep, X discard".into(),
                super::session::Outcome::Timeout => "timeout (400 steps): K keep, X discard".into(),
                super::session::Outcome::SimError(e) => {
                    format!("simulation error ({e}): X discard")
                }
            };
        }
        Ok(())
    }
}
