use mtnav::anatomy::Split;
use mtnav::env::{MtEnv, list_targets};
use mtnav::scripted::{ScriptedController, ScriptedParams};
use mtnav::sim::DeviceId;
use std::path::Path;
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let name = &args[0];
    let mut env = MtEnv::load(Path::new(&args[1]))?;
    let anatomy = env.anatomy().clone();
    let t = list_targets(&anatomy, Split::Test)
        .into_iter()
        .chain(list_targets(&anatomy, Split::Train))
        .find(|t| &t.to_string() == name)
        .unwrap();
    env.reset_to(&t, 0)?;
    let (_, target) = t.resolve(&anatomy)?;
    let mut ctl = ScriptedController::new(
        &anatomy,
        target.pos,
        ScriptedParams {
            catheter_off_mm: std::env::var("OFF")
                .map(|v| v.parse().unwrap())
                .unwrap_or(10.0),
            pull_back_loops: std::env::var("LOOP").map(|v| v == "1").unwrap_or(true),
            ..ScriptedParams::default()
        },
    );
    for step in 0..400 {
        let a = ctl.act_normalised(&anatomy, env.sim());
        let tr = env.step_checked(&a)?;
        let s = env.sim();
        let w = anatomy.snap(&s.tip(DeviceId::Guidewire));
        let c = anatomy.snap(&s.tip(DeviceId::Catheter));
        let pw = ctl.path_to_target(&anatomy, &s.tip(DeviceId::Guidewire));
        let pc = ctl.path_to_target(&anatomy, &s.tip(DeviceId::Catheter));
        println!(
            "{step:3} a=[{:+.2} {:+.2} {:+.2} {:+.2}] w {:>14} {:6.1} | c {:>14} {:6.1} | lw {:6.1} lc {:6.1}",
            a[0],
            a[1],
            a[2],
            a[3],
            anatomy.branches[w.branch].name,
            pw,
            anatomy.branches[c.branch].name,
            pc,
            s.inserted(DeviceId::Guidewire),
            s.inserted(DeviceId::Catheter)
        );
        if tr.terminated || tr.truncated {
            println!("end success={}", tr.info.success);
            break;
        }
    }
    Ok(())
}
