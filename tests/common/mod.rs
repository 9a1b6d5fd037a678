//! Helpers shared by several integration tests (`mod common;`); not every test uses all.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use mtnav::anatomy::{Anatomy, AnatomyConfig, Branch, Vec3};

/// A scratch directory `mtnav-test-{name}-{pid}` under the system's temp directory, emptied
/// when made and removed when dropped — unless the test is panicking, so a failing test's
/// files stay for inspection. Derefs to its path.
pub struct TestDir(PathBuf);

impl TestDir {
    /// A fresh, existing, empty directory.
    pub fn new(name: &str) -> Self {
        let d = Self::absent(name);
        std::fs::create_dir_all(&d.0).unwrap();
        d
    }

    /// The same path, not created (for commands that must create it themselves).
    pub fn absent(name: &str) -> Self {
        let d = std::env::temp_dir().join(format!("mtnav-test-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        TestDir(d)
    }
}

impl std::ops::Deref for TestDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for TestDir {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for TestDir {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// Writes `dir/env.toml`: the shipped environment (absolute paths into `configs/`) with a
/// 60-step timeout, for tiny training runs.
pub fn write_short_env(dir: &Path) {
    let configs = std::fs::canonicalize("configs").unwrap();
    let env_toml = format!(
        "anatomy = \"{0}/anatomy/kcl-mt.toml\"\nguidewire = \"{0}/devices/guidewire.toml\"\n\
         catheter = \"{0}/devices/catheter.toml\"\nsim = \"{0}/sim.toml\"\nmax_steps = 60\n",
        configs.display()
    );
    std::fs::write(dir.join("env.toml"), env_toml).unwrap();
}

/// A straight 300 mm tube along +z of `radius` mm, inserted at the origin, with 4 targets
/// spread from arc `from` to `to` mm (the 2nd and 4th held out).
pub fn tube_with_targets(radius: f64, from: f64, to: f64) -> Anatomy {
    let toml = format!(
        "id = \"tube\"\ncenterlines = \".\"\n[frame]\nremap = [[1.0,0.0,0.0],[0.0,1.0,0.0],[0.0,0.0,1.0]]\n\
         [insertion]\npoint_mm = [0.0, 0.0, 0.0]\ndirection = [0.0, 0.0, 1.0]\n\
         [fluoroscopy]\nrot_z_deg = 0.0\nrot_x_deg = 0.0\n\
         [[target_region]]\nname = \"tube\"\nbranch = \"tube\"\narc_start_mm = {from:?}\n\
         arc_end_mm = {to:?}\ncount = 4\ntest_every = 2\ntest_offset = 1\n"
    );
    let cfg = AnatomyConfig::parse(Path::new("tube.toml"), &toml).unwrap();
    let pts: Vec<Vec3> = (0..=300).map(|k| Vec3::new(0.0, 0.0, k as f64)).collect();
    let b = Branch::new("tube".into(), pts.clone(), vec![radius; pts.len()]);
    Anatomy::from_branches(Path::new("tube.toml"), cfg, vec![b]).unwrap()
}
