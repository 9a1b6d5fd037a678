//! The recording studio: the app as a pure state machine (keys → actions and state changes,
//! no terminal), its drawing into ratatui's TestBackend, and the shipped demonstrations.

use std::path::Path;

use crossterm::event::{KeyCode, KeyEvent, KeyEventKind, KeyEventState, KeyModifiers};
use mtnav::demo::{self, Demonstrator};
use mtnav::env::MtEnv;
use mtnav::record::{App, Command, Session, ui::ui};
use mtnav::sim::DeviceId;
use ratatui::Terminal;
use ratatui::backend::TestBackend;

mod common;
use common::TestDir;

fn app(dir: &Path) -> App {
    let env = MtEnv::load(Path::new("configs/env.toml")).unwrap();
    let session = Session::new(env, "lica", 0, 2, dir, Demonstrator::Human).unwrap();
    App::new(session, 10)
}

fn key(code: KeyCode) -> KeyEvent {
    KeyEvent {
        code,
        modifiers: KeyModifiers::NONE,
        kind: KeyEventKind::Press,
        state: KeyEventState::NONE,
    }
}

fn release(code: KeyCode) -> KeyEvent {
    KeyEvent {
        kind: KeyEventKind::Release,
        ..key(code)
    }
}

#[test]
fn keys_map_to_the_discrete_action_set() {
    let dir = TestDir::absent("keys");
    let mut a = app(&dir);
    assert_eq!(a.action(), demo::ZERO_ACTION);
    a.on_key(key(KeyCode::Up)).unwrap();
    a.on_key(key(KeyCode::Left)).unwrap();
    a.on_key(key(KeyCode::Char('w'))).unwrap();
    a.on_key(key(KeyCode::Char('d'))).unwrap();
    assert_eq!(a.action().levels(), [1, -1, 1, 1]);
    a.on_key(key(KeyCode::Down)).unwrap();
    assert_eq!(
        a.action().levels(),
        [-1, -1, 1, 1],
        "the last key on an axis wins"
    );
    // Without key-release reports a key counts for one control step.
    let before = a.session.env().sim().inserted(DeviceId::Guidewire);
    a.on_key(key(KeyCode::Up)).unwrap();
    a.tick().unwrap();
    assert_eq!(a.session.env().info().steps, 1);
    assert!(a.session.env().sim().inserted(DeviceId::Guidewire) > before + 5.0);
    assert_eq!(
        a.action(),
        demo::ZERO_ACTION,
        "held keys are consumed by the step"
    );
    // With key releases, a held key persists until it is released.
    a.key_releases = true;
    a.on_key(key(KeyCode::Right)).unwrap();
    a.tick().unwrap();
    assert_eq!(a.action().levels(), [0, 1, 0, 0]);
    a.on_key(release(KeyCode::Right)).unwrap();
    assert_eq!(a.action(), demo::ZERO_ACTION);
}

#[test]
fn pause_restart_keep_discard_and_quit() {
    let dir = TestDir::absent("flow");
    let mut a = app(&dir);
    // K before anything happened keeps nothing.
    a.on_key(key(KeyCode::Char('k'))).unwrap();
    assert_eq!(a.kept, 0);
    // Pause: ticks do not step.
    a.on_key(key(KeyCode::Char(' '))).unwrap();
    assert!(a.paused);
    a.on_key(key(KeyCode::Up)).unwrap();
    a.tick().unwrap();
    assert_eq!(a.session.env().info().steps, 0);
    a.on_key(key(KeyCode::Char(' '))).unwrap();
    for _ in 0..3 {
        a.on_key(key(KeyCode::Up)).unwrap();
        a.tick().unwrap();
    }
    assert_eq!(a.session.env().info().steps, 3);
    // Restart: same target, from the beginning.
    let target = a.session.target().clone();
    a.on_key(key(KeyCode::Char('r'))).unwrap();
    assert_eq!(a.session.env().info().steps, 0);
    assert_eq!(a.session.target(), &target);
    // Keep: a finished file, and the next target.
    for _ in 0..4 {
        a.on_key(key(KeyCode::Up)).unwrap();
        a.tick().unwrap();
    }
    a.on_key(key(KeyCode::Enter)).unwrap();
    assert_eq!(a.kept, 1);
    assert_ne!(a.session.target(), &target);
    let kept = a.session.kept()[0].clone();
    let d = demo::read_demo(&kept).unwrap();
    assert_eq!(d.steps.len(), 4);
    assert_eq!(d.meta.demonstrator, Demonstrator::Human);
    assert_eq!(d.meta.target_index, target.index);
    assert_eq!(d.steps[0].action_id.levels(), [1, 0, 0, 0]);
    // Discard: the file in progress disappears.
    a.on_key(key(KeyCode::Up)).unwrap();
    a.tick().unwrap();
    a.on_key(key(KeyCode::Char('x'))).unwrap();
    assert_eq!(a.session.env().info().steps, 0);
    // Quit keys.
    assert_eq!(a.on_key(key(KeyCode::Char('q'))).unwrap(), Command::Quit);
    assert_eq!(a.on_key(key(KeyCode::Esc)).unwrap(), Command::Quit);
    let ctrl_c = KeyEvent {
        modifiers: KeyModifiers::CONTROL,
        ..key(KeyCode::Char('c'))
    };
    assert_eq!(a.on_key(ctrl_c).unwrap(), Command::Quit);
    // Quitting mid-demonstration keeps it, marked incomplete.
    a.on_key(key(KeyCode::Up)).unwrap();
    a.tick().unwrap();
    let unfinished = a
        .session
        .close("quit")
        .unwrap()
        .expect("a file for the unfinished demo");
    let d = demo::read_demo(&unfinished).unwrap();
    assert!(!d.summary.complete);
    assert_eq!(d.summary.end_reason, "quit");
    let files = std::fs::read_dir(&dir).unwrap().count();
    assert_eq!(
        files, 2,
        "the kept and the unfinished demo; the discarded one is gone"
    );
}

fn screen(a: &App, w: u16, h: u16) -> String {
    let mut t = Terminal::new(TestBackend::new(w, h)).unwrap();
    t.draw(|f| ui(f, a)).unwrap();
    let buf = t.backend().buffer().clone();
    (0..h)
        .map(|y| {
            (0..w)
                .map(|x| buf[(x, y)].symbol().to_string())
                .collect::<String>()
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn ui_shows_the_view_the_panel_and_the_key_map() {
    let dir = TestDir::absent("ui");
    let mut a = app(&dir);
    for _ in 0..2 {
        a.on_key(key(KeyCode::Up)).unwrap();
        a.tick().unwrap();
    }
    let s = screen(&a, 120, 40);
    for needle in [
        "fluoroscopy",
        "branch LICA",
        "lica:train:0",
        "step    2 / 400",
        "wire",
        "cath",
        "to target: path",
        "tip force",
        "whole wall",
        "wire push / pull",
        "catheter rotate",
        "keep, next target",
        "recording",
    ] {
        assert!(s.contains(needle), "screen lacks {needle:?}:\n{s}");
    }
    // Braille dots of the vessel outline and the devices.
    assert!(s.chars().any(|c| ('\u{2801}'..='\u{28FF}').contains(&c)));
    a.on_key(key(KeyCode::Char(' '))).unwrap();
    assert!(screen(&a, 120, 40).contains("PAUSED"));
    let small = screen(&a, 60, 20);
    assert!(small.contains("terminal too small"), "{small}");
}

#[test]
fn record_without_a_terminal_says_so() {
    let dir = TestDir::absent("noterm");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mtnav"))
        .args(["record", "--branch", "lica", "--out"])
        .arg(&*dir)
        .stdin(std::process::Stdio::null())
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("interactive terminal") && err.contains("--auto"),
        "{err}"
    );
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mtnav"))
        .args(["record", "--branch", "basilar", "--auto"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown branch"));
}

#[test]
fn shipped_demos_load_and_each_reaches_its_target() {
    let (demos, failures) = demo::read_dir(Path::new("demos"));
    assert!(failures.is_empty(), "{failures:?}");
    for branch in ["lica", "rica"] {
        let mine: Vec<_> = demos.iter().filter(|d| d.meta.branch == branch).collect();
        assert_eq!(
            mine.len(),
            10,
            "{branch}: 10 demonstrations as in the paper"
        );
        for d in mine {
            assert!(
                d.summary.success && d.summary.complete,
                "{}",
                d.path.display()
            );
            assert_eq!(d.meta.target_split, mtnav::anatomy::Split::Train);
            assert_eq!(d.meta.action_set, demo::ACTION_SET_ID);
            let last = d.steps.last().unwrap();
            let tip = mtnav::anatomy::Vec3::from(*last.guidewire_nodes.last().unwrap());
            let target = mtnav::anatomy::Vec3::from(d.meta.target_mm);
            assert!(
                (tip - target).norm() <= 5.0,
                "{}: tip {:.1} mm away",
                d.path.display(),
                (tip - target).norm()
            );
            assert!(last.terminated && last.success);
            assert!(d.steps.len() <= 400);
        }
    }
}
