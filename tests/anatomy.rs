//! Anatomy: loading, error reporting, junction graph and path lengths on kcl-mt and on
//! synthetic vessels.

use std::path::Path;

use mtnav::anatomy::{Anatomy, AnatomyConfig, Branch, Split, Vec3};

mod common;
use common::TestDir;

const KCL: &str = "configs/anatomy/kcl-mt.toml";

fn kcl() -> Anatomy {
    Anatomy::load(Path::new(KCL)).expect("shipped anatomy loads")
}

/// A copy of kcl-mt whose TOML or files a test can break.
fn broken_copy(name: &str, edit: impl FnOnce(&Path)) -> (TestDir, String) {
    let dir = TestDir::new(name);
    let data = dir.join("kcl-mt");
    std::fs::create_dir_all(data.join("centerlines")).unwrap();
    for e in std::fs::read_dir("configs/anatomy/kcl-mt/centerlines").unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, data.join("centerlines").join(p.file_name().unwrap())).unwrap();
    }
    std::fs::copy("configs/anatomy/kcl-mt/lumen.obj", data.join("lumen.obj")).unwrap();
    std::fs::copy(KCL, dir.join("a.toml")).unwrap();
    edit(&dir);
    let err = Anatomy::load(&dir.join("a.toml"))
        .expect_err("broken input must fail")
        .to_string();
    (dir, err)
}

#[test]
fn shipped_anatomy_loads_with_regions_and_split() {
    let a = kcl();
    assert_eq!(a.id, "kcl-mt");
    assert_eq!(a.branches.len(), 25);
    for name in ["lica", "rica"] {
        let r = a.region(name).unwrap();
        assert_eq!(r.targets.len(), 30);
        assert_eq!(r.split(Split::Train).count(), 20);
        assert_eq!(r.split(Split::Test).count(), 10);
        // Evenly spaced along the centreline.
        let arcs: Vec<f64> = r.targets.iter().map(|t| a.arc(&t.pos)).collect();
        let step = arcs[1] - arcs[0];
        assert!(step > 1.0);
        for w in arcs.windows(2) {
            assert!(
                (w[1] - w[0] - step).abs() < 1e-6,
                "targets are evenly spaced"
            );
        }
    }
    assert_eq!(a.branches[a.region("lica").unwrap().branch].name, "LCCA");
    assert_eq!(a.branches[a.insertion.pos.branch].name, "iliac_access");
    assert!((a.insertion.direction.norm() - 1.0).abs() < 1e-12);
}

#[test]
fn missing_toml_field_names_file_and_field() {
    let (_dir, err) = broken_copy("missing", |d| {
        let t = std::fs::read_to_string(d.join("a.toml")).unwrap();
        let t = t.replace("[insertion]", "[insertion_typo]");
        std::fs::write(d.join("a.toml"), t).unwrap();
    });
    assert!(err.contains("a.toml"), "{err}");
    assert!(err.contains("insertion"), "{err}");
}

#[test]
fn non_numeric_radius_names_file_and_field() {
    let (_dir, err) = broken_copy("radius", |d| {
        let f = d.join("kcl-mt/centerlines/bct.mrk.json");
        let mut j: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&f).unwrap()).unwrap();
        let m = &mut j["markups"][0]["measurements"];
        for x in m.as_array_mut().unwrap() {
            if x["name"] == "Radius" {
                x["controlPointValues"][3] = serde_json::json!("wide");
            }
        }
        std::fs::write(&f, j.to_string()).unwrap();
    });
    assert!(err.contains("bct.mrk.json"), "{err}");
    assert!(err.contains("Radius") && err.contains("[3]"), "{err}");
}

#[test]
fn empty_curve_is_an_error() {
    let (_dir, err) = broken_copy("empty", |d| {
        let f = d.join("kcl-mt/centerlines/rsa.mrk.json");
        let mut j: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&f).unwrap()).unwrap();
        j["markups"][0]["controlPoints"] = serde_json::json!([]);
        std::fs::write(&f, j.to_string()).unwrap();
    });
    assert!(
        err.contains("rsa.mrk.json")
            && err.contains("controlPoints")
            && err.contains("empty curve"),
        "{err}"
    );
}

#[test]
fn unreadable_and_malformed_obj_are_errors() {
    let (_dir, err) = broken_copy("noobj", |d| {
        std::fs::remove_file(d.join("kcl-mt/lumen.obj")).unwrap();
    });
    assert!(
        err.contains("lumen.obj") && err.contains("cannot read"),
        "{err}"
    );
    let (_dir, err) = broken_copy("badobj", |d| {
        std::fs::write(
            d.join("kcl-mt/lumen.obj"),
            "v 0 0 0\nv 1 0 0\nv 0 1 x\nf 1 2 3\n",
        )
        .unwrap();
    });
    assert!(err.contains("lumen.obj") && err.contains("line 3"), "{err}");
    let (_dir, err) = broken_copy("badface", |d| {
        std::fs::write(
            d.join("kcl-mt/lumen.obj"),
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n",
        )
        .unwrap();
    });
    assert!(
        err.contains("line 4") && err.contains("out of range"),
        "{err}"
    );
}

#[test]
fn kcl_is_one_connected_tree() {
    let a = kcl();
    let root = a.insertion.pos.branch;
    for (i, p) in a.parent.iter().enumerate() {
        if i == root {
            assert!(p.is_none());
            continue;
        }
        // Walking up the parents reaches the root without cycles.
        let mut cur = i;
        let mut steps = 0;
        while let Some(q) = a.parent[cur] {
            cur = q;
            steps += 1;
            assert!(steps <= a.branches.len(), "cycle in parents");
        }
        assert_eq!(cur, root, "{} is connected", a.branches[i].name);
    }
    let name = |i: Option<usize>| i.map(|i| a.branches[i].name.as_str());
    assert_eq!(
        name(a.parent[a.branch_index("bct").unwrap()]),
        Some("aorta_arch")
    );
    assert_eq!(
        name(a.parent[a.branch_index("LCCA").unwrap()]),
        Some("aorta_arch")
    );
    assert_eq!(name(a.parent[a.branch_index("RCCA").unwrap()]), Some("bct"));
    let b = |n: &str| a.branch_index(n).unwrap();
    assert!(a.is_within(b("RCCA"), b("bct")));
    assert!(a.is_within(b("bct"), b("bct")));
    assert!(a.is_within(b("LCCA"), root));
    assert!(!a.is_within(b("LCCA"), b("bct")));
    assert!(!a.is_within(b("bct"), b("RCCA")));
}

/// The length from `from` (arc s on its branch) to the end of a branch, etc., summed by hand.
#[test]
fn routes_to_targets_pass_the_right_vessels_and_lengths_add_up() {
    let a = kcl();
    let idx = |n: &str| a.branch_index(n).unwrap();
    let names = |r: &[usize]| {
        r.iter()
            .map(|&i| a.branches[i].name.clone())
            .collect::<Vec<_>>()
    };
    let junction_arc = |child: &str| {
        let j = a
            .junctions
            .iter()
            .find(|j| j.branch == idx(child) && !j.at_end)
            .unwrap();
        (j.onto.branch, a.arc(&j.onto))
    };
    // Insertion sits at the distal end of iliac_access, whose origin joins the descending
    // aorta's distal end; the descending aorta's origin joins the arch's distal end.
    let ins_arc = a.arc(&a.insertion.pos);
    let common = ins_arc + a.branches[idx("aorta_descending")].length();
    let arch_len = a.branches[idx("aorta_arch")].length();
    for region in ["lica", "rica"] {
        for t in &a.region(region).unwrap().targets {
            let (len, route) = a.route(a.insertion.pos, t.pos);
            let route = names(&route);
            let expected: &[&str] = if region == "lica" {
                &["iliac_access", "aorta_descending", "aorta_arch", "LCCA"]
            } else {
                &[
                    "iliac_access",
                    "aorta_descending",
                    "aorta_arch",
                    "bct",
                    "RCCA",
                ]
            };
            assert_eq!(route, expected, "{region} target {}", t.index);
            let by_hand = if region == "lica" {
                let (on, s) = junction_arc("LCCA");
                assert_eq!(on, idx("aorta_arch"));
                common + (arch_len - s) + a.arc(&t.pos)
            } else {
                let (on, s) = junction_arc("bct");
                assert_eq!(on, idx("aorta_arch"));
                common + (arch_len - s) + a.branches[idx("bct")].length() + a.arc(&t.pos)
            };
            assert!(
                (len - by_hand).abs() < 0.5,
                "{region} {}: dijkstra {len} vs summed {by_hand}",
                t.index
            );
            // path_length between the 3D points agrees with the route length.
            let pl = a.path_length(&a.position(&a.insertion.pos), &t.point);
            assert!((pl - len).abs() < 0.5, "{pl} vs {len}");
        }
    }
}

fn synthetic(branches: Vec<Branch>, insertion: [f64; 3], dir: [f64; 3]) -> Anatomy {
    let toml = format!(
        "id = \"synthetic\"\ncenterlines = \".\"\n[frame]\nremap = [[1.0,0.0,0.0],[0.0,1.0,0.0],[0.0,0.0,1.0]]\n\
         [insertion]\npoint_mm = {insertion:?}\ndirection = {dir:?}\n[fluoroscopy]\nrot_z_deg = 0.0\nrot_x_deg = 0.0\n"
    );
    let cfg = AnatomyConfig::parse(Path::new("synthetic.toml"), &toml).unwrap();
    Anatomy::from_branches(Path::new("synthetic.toml"), cfg, branches).unwrap()
}

fn polyline(name: &str, pts: &[[f64; 3]], step: f64, r: f64) -> Branch {
    let mut out = vec![Vec3::from(pts[0])];
    for w in pts.windows(2) {
        let (a, b) = (Vec3::from(w[0]), Vec3::from(w[1]));
        let n = ((b - a).norm() / step).ceil() as usize;
        for k in 1..=n {
            out.push(a + (b - a) * (k as f64 / n as f64));
        }
    }
    let radii = vec![r; out.len()];
    Branch::new(name.into(), out, radii)
}

#[test]
fn path_length_is_shortest_by_length_not_by_junction_count() {
    // From S=(0,0,0) to T=(0,0,100): one long branch (a 240 mm detour, no junction on the
    // way) or three short branches chained through two junctions (straight, 100 mm).
    let long = polyline(
        "a_long",
        &[
            [0.0, 0.0, 0.0],
            [70.0, 0.0, 0.0],
            [70.0, 0.0, 100.0],
            [0.0, 0.0, 100.0],
        ],
        1.0,
        2.0,
    );
    let s1 = polyline("b1", &[[0.0, 0.0, 0.0], [0.0, 0.0, 30.0]], 1.0, 2.0);
    let s2 = polyline("b2", &[[0.0, 0.0, 30.0], [0.0, 0.0, 60.0]], 1.0, 2.0);
    let s3 = polyline("b3", &[[0.0, 0.0, 60.0], [0.0, 0.0, 100.0]], 1.0, 2.0);
    let a = synthetic(vec![long, s1, s2, s3], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]);
    let len = a.path_length(&Vec3::new(0.0, 0.0, 5.0), &Vec3::new(0.0, 0.0, 95.0));
    assert!(
        (len - 90.0).abs() < 1e-6,
        "shortest route is 90 mm through b2, got {len}"
    );
    // A point on the detour is reached along it.
    let len2 = a.path_length(&Vec3::new(0.0, 0.0, 0.0), &Vec3::new(70.0, 0.0, 50.0));
    assert!((len2 - 120.0).abs() < 1e-6, "got {len2}");
}
