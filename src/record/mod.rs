//! The recording studio (`mtnav record`): a full-screen terminal app in which an expert
//! drives the guidewire and catheter, and a headless scripted demonstrator; both write one
//! MCAP demonstration per episode (see `crate::demo`).
//!
//! Structure (ratatui's pattern): `session` (environment + demonstration file, no drawing),
//! `app` (pure state machine over key events), `ui` (pure drawing), `terminal` (the thin
//! event loop), `auto` (the scripted demonstrator).

pub mod app;
pub mod auto;
pub mod session;
pub mod terminal;
pub mod ui;

pub use app::{App, Command, KEY_MAP};
pub use session::{Outcome, RecordError, Session};
