//! Fluoroscopy projection: rotation about z, then x, then drop y.

use mtnav::anatomy::Vec3;
use mtnav::fluoro::Fluoro;

fn close(a: [f64; 2], b: [f64; 2]) {
    assert!(
        (a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9,
        "{a:?} vs {b:?}"
    );
}

#[test]
fn identity_view_drops_y() {
    close(
        Fluoro::from_degrees(0.0, 0.0).project(&Vec3::new(1.0, 2.0, 3.0)),
        [1.0, 3.0],
    );
}

#[test]
fn quarter_turns() {
    let z90 = Fluoro::from_degrees(90.0, 0.0);
    close(z90.project(&Vec3::new(1.0, 0.0, 0.0)), [0.0, 0.0]); // x -> y, then dropped
    close(z90.project(&Vec3::new(0.0, 1.0, 0.0)), [-1.0, 0.0]); // y -> -x
    let x90 = Fluoro::from_degrees(0.0, 90.0);
    close(x90.project(&Vec3::new(0.0, 1.0, 0.0)), [0.0, 1.0]); // y -> z
    close(x90.project(&Vec3::new(0.0, 0.0, 1.0)), [0.0, 0.0]); // z -> -y, dropped
}

#[test]
fn z_first_then_x() {
    // kcl-mt's view: 20 deg about z, then 5 deg about x.
    let (a, b) = (20f64.to_radians(), 5f64.to_radians());
    let p = Vec3::new(10.0, -4.0, 300.0);
    let (x1, y1, z1) = (
        a.cos() * p.x - a.sin() * p.y,
        a.sin() * p.x + a.cos() * p.y,
        p.z,
    );
    let expected = [x1, b.sin() * y1 + b.cos() * z1];
    close(Fluoro::from_degrees(20.0, 5.0).project(&p), expected);
    // Order matters: x first then z gives a different point.
    let (y2, z2) = (b.cos() * p.y - b.sin() * p.z, b.sin() * p.y + b.cos() * p.z);
    let x_then_z = [a.cos() * p.x - a.sin() * y2, z2];
    let got = Fluoro::from_degrees(20.0, 5.0).project(&p);
    assert!((got[0] - x_then_z[0]).abs() > 1e-3);
}
