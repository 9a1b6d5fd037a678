//! The scripted demonstrator (`mtnav record --auto`): the privileged expert of
//! `crate::scripted` drives, its speeds snapped to the same 81-action discrete set a person
//! uses, and the session records the same messages with demonstrator = scripted.

use crate::demo::{ActionId, nearest};
use crate::scripted::{ScriptedController, ScriptedParams};

use super::session::{Outcome, RecordError, Session};

/// One scripted attempt on the session's current target with the expert's parameters of
/// attempt number `attempt` ([`ScriptedParams::varied`]): steps until the episode ends.
pub fn drive_one(session: &mut Session, attempt: u32) -> Result<Outcome, RecordError> {
    let anatomy = session.env().anatomy().clone();
    let (_, target) = session.target().resolve(&anatomy)?;
    let mut ctl = ScriptedController::new(&anatomy, target.pos, ScriptedParams::varied(attempt));
    loop {
        if let Some(o) = session.outcome() {
            return Ok(o.clone());
        }
        let a = ctl.act_normalised(&anatomy, session.env().sim());
        let id: ActionId = nearest(&a);
        session.step(id)?;
    }
}
