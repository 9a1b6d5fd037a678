//! Generated patients: a parametric aorto-iliac + aortic-arch + neck vessel tree of a given
//! clinical arch type, drawn from published morphometric ranges with a seed, written in the
//! same files as kcl-mt (3D Slicer `.mrk.json` centrelines with `Radius`, and an anatomy TOML)
//! and loaded by the same [`Anatomy::load`](super::Anatomy::load).
//!
//! The idea follows stEVE's `AorticArch` (Karstensen et al.: arch types from parametric
//! branch curves with random variation); the construction and the numbers here are our own.
//!
//! ## Tree (branch names as in kcl-mt where kcl-mt has the vessel)
//! `iliac_access` (insertion at its distal end) → `aorta_descending` → the arch, cut 3 mm
//! before each great-vessel origin into `aorta_arch_zone3` (LSA origin to the descending
//! aorta), `aorta_arch_zone2` (LCCA origin), `aorta_arch_zone1` (BCT origin) and
//! `aorta_ascending` (down to the aortic root; zones after Ishimaru, see Mitchell RS et al.,
//! J Thorac Cardiovasc Surg 2002;124:1146–1148), with `iliac_contra`; on the arch
//! `bct` (→ `rsa` → `RVA`, and `RCCA`), `LCCA` (from `bct` in a bovine arch) and `lsa`
//! (→ `LVA`); each CCA ends at the carotid bifurcation into the ICA (`LICA`, `RICA`, the
//! cervical segment, carrying the targets) and the ECA (`LECA`, `RECA`: the wrong-branch
//! trap), and each ICA continues through the skull base as an intracranial stub
//! (`LICA_intracranial`, `RICA_intracranial`: petrous bend, cavernous rise).
//!
//! ## Arch type (the clinical definition)
//! The vertical distance from the top of the arch to the brachiocephalic-trunk origin in
//! multiples of the left CCA diameter: type I < 1, II 1–2, III > 2 (Madhwal S et al.,
//! J Invasive Cardiol 2008;20:200–204); bovine: the left CCA arises from the trunk (Layton KF
//! et al., AJNR 2006;27:1541–1542). The multiple is drawn uniformly inside the type's range
//! (I 0.2–0.8, II 1.2–1.8, III 2.2–3.0, bovine 0.2–1.8) and realised by lowering the ascending
//! (right) side of the arch below its top, as the great vessels shift caudally in type II/III
//! arches (Tayal R et al., J Cardiol Curr Res 2016;6:00191); [`arch_measure`] re-measures it
//! on the written files.
//!
//! ## Morphometric sources (mean ± SD unless noted; diameters are lumen diameters)
//! - Thoracic aorta (Hager A et al., J Thorac Cardiovasc Surg 2002;123:1060–1066, helical CT,
//!   70 adults): ascending 30.9 ± 4.1 mm, proximal to the innominate 29.4 ± 4.2, proximal
//!   transverse arch 27.7 ± 3.7, distal arch 26.1 ± 4.1, isthmus 24.7 ± 4.0, diaphragm
//!   24.3 ± 3.5. One z-score per patient scales all levels together.
//! - Abdominal aorta at the bifurcation 18.6 ± 2.2 mm (Allison MA et al., J Vasc Surg
//!   2008;48:121–127); common iliac 13.4 ± 2.0 mm (men) / 12.2 ± 1.2 mm (women) (Päivänsalo MJ
//!   et al., Atherosclerosis 2000;153:99–106).
//! - Arch branches (Shin IY et al., J Korean Neurosurg Soc 2008;44:78–83, 25 cadavers): arch
//!   plane at 62.2° to the coronal plane; branch take-off angles from the arch 65.3° (BCT)
//!   and 63.8° (LSA), used from the arch tangent towards the vessel's course (the paper's
//!   46.9° for the LCCA is not used: Shin et al. do not say from which side of the tangent it
//!   is measured, and from the distal side it points the LCCA 43° back along the arch, which
//!   the scripted expert's J wire could not enter in type II arches — 0/3 LICA targets, 6/6
//!   with the LCCA leaving perpendicular to the arch; so the LCCA leaves perpendicular to the
//!   arch, leaning towards its course); BCT origin → RCCA origin (trunk length) 32.5 mm; LSA origin →
//!   LVA origin 33.8 mm; origins 0.9 mm right, 12.3 and 22.8 mm left of the midline (LCCA at
//!   ~56 % of the BCT–LSA spacing). BCT–LSA origin spacing 32.8 ± 6.2 mm and trunk length SD
//!   5.3 mm (Herrera Ortiz NE et al., Int J Morphol, 122 autopsy arches). BCT diameter
//!   11.2 ± 2.3 mm (cadaveric, NRI Guntur study); subclavian 7.7 ± 1.1 mm (Herrera Ortiz).
//! - Carotids (Krejza J et al., Stroke 2006;37:1103–1105, 500 patients, ultrasound): CCA
//!   6.52 ± 0.98 mm (men) / 6.10 ± 0.80 mm (women), ICA 5.11 ± 0.87 / 4.66 ± 0.78 mm. ICA bulb
//!   7.59 ± 1.00 mm and distal cervical ICA 4.67 ± 0.47 mm; intracranial ICA 4.53 ± 0.47 mm
//!   tapering to 2.71 ± 0.37 mm at the MCA (Baz RA et al., Medicina 2021;57:832, CTA). ECA
//!   5.1 mm against a CCA of 7.2 mm on CTA (Sasikumar N et al., Cureus 2023;15:e35624): ECA =
//!   0.71 × CCA here.
//! - Carotid lengths and tortuosity (Choudhry FA et al., J NeuroIntervent Surg 2016;8:536–540,
//!   CTA, 100 patients): arch → bifurcation 136 ± 12 mm right (with the BCT), 124 ± 14 mm
//!   left; bifurcation → skull base (cervical ICA) 86 ± 14 / 84 ± 14 mm; tortuosity (centreline
//!   length / straight distance) CCA 1.1 ± 0.1, ICA 1.1 ± 0.1 under 60 years and 1.3 ± 0.1 from
//!   60 (one of the two age groups is drawn per patient).
//! - ICA angle to the CCA axis: median 31–33° (Wang J et al., Neurologist 2022;27:240–244).
//! - Vertebral arteries: 2.6–4.5 mm (above the ≤ 2.5 mm hypoplasia cut-off of Chen YY et al.,
//!   Ultrasound Med Biol 2010;36:38–43; mean 3.5 mm assumed).
//!
//! Assumed (no source here; chosen to resemble kcl-mt and typical CTA): arch width 60–80 mm
//! (ascending to descending centreline), descending-limb drop 20–35 mm, ascending aorta
//! 30–50 mm, descending + abdominal aorta 260–320 mm vertical, iliac half-angle 25–35°,
//! access iliac 80–100 mm, ECA trunk 50–70 mm (no side branches), take-off angle SDs 8°,
//! the lateral/AP placement of the bifurcations and the vertebrals' course. The vertebrals end
//! at the skull base without a basilar confluence, so the tree has no loop.
//!
//! Frame: the simulation frame itself (identity remap), which is LPS: +x patient left,
//! +y posterior, +z head. Centrelines are resampled at 1 mm (as kcl-mt).

use std::path::{Path, PathBuf};

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

use super::check::{self, ArchMeasure, CheckLimits};
use super::slicer::markups_curve_json;
use super::{Anatomy, AnatomyError, Vec3};

/// Clinical aortic arch type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
pub enum ArchType {
    I,
    II,
    III,
    Bovine,
}

impl ArchType {
    pub const ALL: [ArchType; 4] = [ArchType::I, ArchType::II, ArchType::III, ArchType::Bovine];

    /// "I", "II", "III", "bovine".
    pub fn name(self) -> &'static str {
        match self {
            ArchType::I => "I",
            ArchType::II => "II",
            ArchType::III => "III",
            ArchType::Bovine => "bovine",
        }
    }

    /// The drawn range of (arch top − BCT origin) / LCCA diameter.
    fn ratio_range(self) -> (f64, f64) {
        match self {
            ArchType::I => (0.2, 0.8),
            ArchType::II => (1.2, 1.8),
            ArchType::III => (2.2, 3.0),
            ArchType::Bovine => (0.2, 1.8),
        }
    }
}

impl std::str::FromStr for ArchType {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "I" | "1" => Ok(ArchType::I),
            "II" | "2" => Ok(ArchType::II),
            "III" | "3" => Ok(ArchType::III),
            "bovine" => Ok(ArchType::Bovine),
            other => Err(format!(
                "unknown arch type `{other}` (expected I, II, III or bovine)"
            )),
        }
    }
}

impl std::fmt::Display for ArchType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Errors writing a generated anatomy.
#[derive(Debug, thiserror::Error)]
pub enum GenerateError {
    #[error("{path}: exists and is not an empty directory (choose a new --out)")]
    OutNotEmpty { path: PathBuf },
    #[error("{path}: cannot write: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Anatomy(#[from] AnatomyError),
    #[error("{id}: generated anatomy fails the check `{check}`: {detail}")]
    Check {
        id: String,
        check: String,
        detail: String,
    },
}

/// The drawn patient: every number the geometry is built from (mm, degrees).
#[derive(Debug, Clone, serde::Serialize)]
pub struct Morphometry {
    pub male: bool,
    pub aorta_size_z: f64,
    pub over_60: bool,
    pub arch_plane_deg: f64,
    pub arch_width_mm: f64,
    pub arch_drop_lcca_diameters: f64,
    pub ascending_limb_drop_mm: f64,
    pub descending_limb_drop_mm: f64,
    pub ascending_length_mm: f64,
    pub descending_vertical_mm: f64,
    pub aorta_diameters_mm: [f64; 7],
    pub bifurcation_diameter_mm: f64,
    pub common_iliac_diameter_mm: f64,
    pub bct_length_mm: f64,
    pub bct_diameter_mm: f64,
    pub bct_lsa_spacing_mm: f64,
    /// Take-off angles from the arch tangent [BCT, LCCA, LSA]; the LCCA's is drawn but not
    /// used (it leaves perpendicular to the arch, see the module doc).
    pub takeoff_deg: [f64; 3],
    pub subclavian_diameter_mm: f64,
    pub cca_diameter_mm: f64,
    pub ica_diameter_mm: f64,
    pub ica_bulb_diameter_mm: f64,
    pub ica_distal_diameter_mm: f64,
    pub eca_diameter_mm: f64,
    pub cca_length_mm: [f64; 2],
    pub ica_length_mm: [f64; 2],
    pub cca_tortuosity: [f64; 2],
    pub ica_tortuosity: [f64; 2],
    pub ica_angle_deg: [f64; 2],
    pub eca_angle_deg: [f64; 2],
    pub vertebral_diameter_mm: [f64; 2],
}

/// One generated anatomy, in memory.
#[derive(Debug, Clone)]
pub struct GeneratedAnatomy {
    /// `gen-<type>-s<seed>`, also the TOML's file stem.
    pub id: String,
    pub arch_type: ArchType,
    pub seed: u64,
    pub morphometry: Morphometry,
    /// (name, centreline points, radii) in the simulation frame, mm.
    pub branches: Vec<(String, Vec<Vec3>, Vec<f64>)>,
    /// Target regions: (name, branch, arc start, arc end) in mm.
    pub regions: Vec<(&'static str, &'static str, f64, f64)>,
    pub insertion: (Vec3, Vec3),
    pub fluoro_deg: (f64, f64),
    /// Realised tortuosity (length / chord) of the four neck vessels [RCCA, LCCA, RICA, LICA].
    pub tortuosity: [f64; 4],
}

/// Truncated normal draw: `mean + sd · N(0,1)`, clamped to [lo, hi].
fn normal(rng: &mut StdRng, mean: f64, sd: f64, lo: f64, hi: f64) -> f64 {
    let z: f64 = Normal::new(0.0, 1.0).map_or(0.0, |n| n.sample(rng));
    (mean + sd * z).clamp(lo, hi)
}

/// Cubic Hermite segment from `p0` (tangent `m0`) to `p1` (tangent `m1`), `n` + 1 points.
fn hermite(p0: Vec3, m0: Vec3, p1: Vec3, m1: Vec3, n: usize) -> Vec<Vec3> {
    (0..=n)
        .map(|k| {
            let t = k as f64 / n as f64;
            let (t2, t3) = (t * t, t * t * t);
            p0 * (2.0 * t3 - 3.0 * t2 + 1.0)
                + m0 * (t3 - 2.0 * t2 + t)
                + p1 * (-2.0 * t3 + 3.0 * t2)
                + m1 * (t3 - t2)
        })
        .collect()
}

/// A smooth curve through `(point, tangent)` knots (Hermite segments, 200 samples each).
fn spline(knots: &[(Vec3, Vec3)]) -> Vec<Vec3> {
    let mut out = vec![knots[0].0];
    for w in knots.windows(2) {
        out.extend(
            hermite(w[0].0, w[0].1, w[1].0, w[1].1, 200)
                .into_iter()
                .skip(1),
        );
    }
    out
}

fn arc_lengths(p: &[Vec3]) -> Vec<f64> {
    let mut s = vec![0.0];
    for w in p.windows(2) {
        s.push(s[s.len() - 1] + (w[1] - w[0]).norm());
    }
    s
}

/// Resamples a dense polyline at `spacing` mm of arc; the first and last points are kept.
fn resample(p: &[Vec3], spacing: f64) -> Vec<Vec3> {
    let s = arc_lengths(p);
    let total = s[s.len() - 1];
    let n = (total / spacing).round().max(1.0) as usize;
    let mut out = Vec::with_capacity(n + 1);
    let mut j = 0;
    for k in 0..=n {
        let target = total * k as f64 / n as f64;
        while j + 2 < s.len() && s[j + 1] < target {
            j += 1;
        }
        let len = s[j + 1] - s[j];
        let t = if len > 0.0 {
            ((target - s[j]) / len).clamp(0.0, 1.0)
        } else {
            0.0
        };
        out.push(p[j] * (1.0 - t) + p[j + 1] * t);
    }
    out[0] = p[0];
    out[n] = p[p.len() - 1];
    out
}

/// Two unit vectors perpendicular to `d` (and to each other).
fn perpendiculars(d: Vec3) -> (Vec3, Vec3) {
    let helper = if d.x.abs() < 0.9 {
        Vec3::x()
    } else {
        Vec3::y()
    };
    let e1 = d.cross(&helper).normalize();
    (e1, d.cross(&e1).normalize())
}

/// Adds a smooth 3D wiggle (zero with zero slope at both ends) to a dense curve so that its
/// length over its chord reaches `tortuosity`; returns the curve and the realised tortuosity.
/// `half_waves` sets the wiggle's wavelength; the amplitude is found by bisection. The wiggle
/// swings both ways along `e1` and only towards `+e2` (so a vessel can bend away from a
/// neighbour without ever turning back towards it); `e1`, `e2` ⟂ the chord.
fn with_tortuosity(
    base: &[Vec3],
    tortuosity: f64,
    half_waves: f64,
    phase: f64,
    (e1, e2): (Vec3, Vec3),
) -> (Vec<Vec3>, f64) {
    let chord = (base[base.len() - 1] - base[0]).norm();
    let s = arc_lengths(base);
    let total = s[s.len() - 1];
    let wiggle = |amp: f64| -> Vec<Vec3> {
        base.iter()
            .zip(&s)
            .map(|(p, &si)| {
                let u = si / total;
                // sin² envelope: no offset and no change of direction at either end.
                let env = (std::f64::consts::PI * u).sin().powi(2);
                let w = half_waves * std::f64::consts::PI * u + phase;
                p + (e1 * w.sin() + e2 * (0.8 * w.cos().powi(2))) * (amp * env)
            })
            .collect()
    };
    let tort = |c: &[Vec3]| arc_lengths(c)[c.len() - 1] / chord;
    if tort(base) >= tortuosity {
        return (base.to_vec(), tort(base));
    }
    let (mut lo, mut hi) = (0.0, chord);
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if tort(&wiggle(mid)) < tortuosity {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let c = wiggle(lo);
    let t = tort(&c);
    (c, t)
}

/// Piecewise-linear radius profile over arc length: `(arc_mm, radius_mm)` knots.
fn radii_along(points: &[Vec3], knots: &[(f64, f64)]) -> Vec<f64> {
    let mut knots = knots.to_vec();
    knots.sort_by(|a, b| a.0.total_cmp(&b.0));
    let s = arc_lengths(points);
    let total = s[s.len() - 1];
    s.iter()
        .map(|&si| {
            let x = si.min(total);
            let k = knots
                .iter()
                .rposition(|kn| kn.0 <= x)
                .unwrap_or(0)
                .min(knots.len() - 1);
            if k + 1 >= knots.len() {
                return knots[knots.len() - 1].1;
            }
            let (a, b) = (knots[k], knots[k + 1]);
            let t = if b.0 > a.0 {
                ((x - a.0) / (b.0 - a.0)).clamp(0.0, 1.0)
            } else {
                0.0
            };
            a.1 + (b.1 - a.1) * t
        })
        .collect()
}

/// Index of the point of `p` nearest to arc length `s` (mm).
fn index_at_arc(p: &[Vec3], s: f64) -> usize {
    let a = arc_lengths(p);
    a.iter()
        .enumerate()
        .min_by(|x, y| (x.1 - s).abs().total_cmp(&(y.1 - s).abs()))
        .map_or(0, |(i, _)| i)
}

/// Unit tangent of a resampled polyline at point `i`.
fn tangent(p: &[Vec3], i: usize) -> Vec3 {
    let (a, b) = (i.saturating_sub(1), (i + 1).min(p.len() - 1));
    (p[b] - p[a]).normalize()
}

/// `d` turned by `deg` degrees from `t` toward `toward` (made perpendicular to `t`).
fn turn(t: Vec3, toward: Vec3, deg: f64) -> Vec3 {
    let n = (toward - t * t.dot(&toward)).normalize();
    let a = deg.to_radians();
    (t * a.cos() + n * a.sin()).normalize()
}

/// Draws one anatomy of `arch_type` from `seed` (the same pair gives the same anatomy).
pub fn generate(arch_type: ArchType, seed: u64) -> GeneratedAnatomy {
    let type_index = ArchType::ALL
        .iter()
        .position(|&t| t == arch_type)
        .unwrap_or(0) as u64;
    let mut rng = StdRng::seed_from_u64(seed.wrapping_mul(4).wrapping_add(type_index));
    let r = &mut rng;
    let male = r.random_bool(0.5);
    let over_60 = r.random_bool(0.5);
    let zs = normal(r, 0.0, 1.0, -2.0, 2.0);
    // Hager et al. 2002: ascending, proximal to innominate, proximal arch, distal arch,
    // isthmus, diaphragm; then Allison et al. 2008 at the bifurcation.
    let hager = [
        (30.9, 4.1),
        (29.4, 4.2),
        (27.7, 3.7),
        (26.1, 4.1),
        (24.7, 4.0),
        (24.3, 3.5),
        (18.6, 2.2),
    ];
    let aorta_d = hager.map(|(m, sd)| m + zs * sd);
    let bif_d = aorta_d[6];
    let cia_d = if male {
        normal(r, 13.4, 2.0, 9.0, 18.0)
    } else {
        normal(r, 12.2, 1.2, 9.0, 16.0)
    };
    let (cca_m, cca_sd, ica_m, ica_sd) = if male {
        (6.52, 0.98, 5.11, 0.87)
    } else {
        (6.10, 0.80, 4.66, 0.78)
    };
    let cca_d = normal(r, cca_m, cca_sd, 4.5, 8.5);
    let ica_d = normal(r, ica_m, ica_sd, 3.5, 6.5).min(cca_d - 0.3);
    let bulb_d = normal(r, 7.59, 1.00, ica_d + 0.5, 10.0);
    let ica_distal_d = normal(r, 4.67, 0.47, 3.3, ica_d);
    let eca_d = 0.71 * cca_d;
    let (lo, hi) = arch_type.ratio_range();
    let k = r.random_range(lo..=hi);
    let drop = k * cca_d;
    let psi = normal(r, 62.2, 8.0, 45.0, 80.0);
    let width = r.random_range(60.0..=80.0);
    let h_asc = drop + r.random_range(8.0..=15.0);
    let h_desc = r.random_range(20.0..=35.0);
    let l_asc = r.random_range(30.0..=50.0);
    let l_desc = r.random_range(260.0..=320.0);
    let bct_len = normal(r, 32.5, 5.3, 22.0, 45.0);
    let bct_d = normal(r, 11.2, 2.3, 8.0, 15.0);
    let spacing = normal(r, 32.8, 6.2, 22.0, 45.0);
    let takeoff = [
        normal(r, 65.3, 8.0, 45.0, 85.0),
        normal(r, 46.9, 8.0, 30.0, 65.0),
        normal(r, 63.8, 8.0, 45.0, 85.0),
    ];
    let sub_d = normal(r, 7.7, 1.1, 5.5, 10.0);
    let cca_len = [
        normal(r, 136.0, 12.0, 110.0, 165.0) - bct_len,
        normal(r, 124.0, 14.0, 95.0, 155.0),
    ];
    let ica_len = [
        normal(r, 86.0, 14.0, 60.0, 115.0),
        normal(r, 84.0, 14.0, 60.0, 115.0),
    ];
    let cca_tort = [
        normal(r, 1.1, 0.1, 1.02, 1.3),
        normal(r, 1.1, 0.1, 1.02, 1.3),
    ];
    let ica_mean = if over_60 { 1.3 } else { 1.1 };
    let ica_tort = [
        normal(r, ica_mean, 0.1, 1.03, 1.45),
        normal(r, ica_mean, 0.1, 1.03, 1.45),
    ];
    let ica_angle = [
        normal(r, 32.0, 8.0, 15.0, 50.0),
        normal(r, 32.0, 8.0, 15.0, 50.0),
    ];
    let eca_angle = [
        normal(r, 25.0, 8.0, 10.0, 45.0),
        normal(r, 25.0, 8.0, 10.0, 45.0),
    ];
    let va_d = [normal(r, 3.5, 0.5, 2.6, 4.5), normal(r, 3.5, 0.5, 2.6, 4.5)];

    let mut branches: Vec<(String, Vec<Vec3>, Vec<f64>)> = Vec::new();
    let z = Vec3::z();
    // ---- Aortic arch in its plane: u along h (ascending -> descending side), v up.
    let h = Vec3::new(psi.to_radians().cos(), psi.to_radians().sin(), 0.0);
    let top = Vec3::new(0.0, 0.0, 400.0);
    let a = width / 2.0;
    let at = |u: f64, v: f64| top + h * u + z * v;
    let arch_dense = spline(&[
        (at(-a, -(h_asc + l_asc)), z * l_asc),
        (at(-a, -h_asc), z * (1.657 * h_asc)),
        (at(0.0, 0.0), h * (1.657 * a)),
        (at(a, -h_desc), -z * (1.657 * h_desc)),
    ]);
    let arch = resample(&arch_dense, 1.0);
    let arch_s = arc_lengths(&arch);
    // The BCT leaves the ascending side where the centreline is `drop` below the top.
    let i_top = (0..arch.len())
        .max_by(|&x, &y| arch[x].z.total_cmp(&arch[y].z))
        .unwrap_or(0);
    let i_bct = (0..i_top)
        .min_by(|&x, &y| {
            (arch[x].z - (top.z - drop))
                .abs()
                .total_cmp(&(arch[y].z - (top.z - drop)).abs())
        })
        .unwrap_or(0);
    let i_lsa = index_at_arc(&arch, arch_s[i_bct] + spacing);
    let i_lcca = index_at_arc(&arch, arch_s[i_bct] + 0.56 * spacing);
    let arch_len = arch_s[arch_s.len() - 1];
    let ar = |d: f64| d / 2.0;
    let arch_r = radii_along(
        &arch,
        &[
            (0.0, ar(aorta_d[0])),
            (arch_s[i_bct], ar(aorta_d[1])),
            (arch_s[i_top], ar(aorta_d[2])),
            (arch_s[i_lsa], ar(aorta_d[3])),
            (arch_len, ar(aorta_d[4])),
        ],
    );
    let arch_normal = h.cross(&z).normalize();
    // Outward (convex side) direction in the arch plane at point i.
    let outward = |i: usize| arch_normal.cross(&tangent(&arch, i));
    // A branch leaves the arch at `deg` from the arch tangent, leaning towards `goal`.
    let takeoff_dir = |i: usize, deg: f64, goal: Vec3| {
        let t = tangent(&arch, i);
        let g = goal - arch[i];
        let toward = if (g - t * t.dot(&g)).norm() > 1e-6 {
            g
        } else {
            outward(i)
        };
        turn(t, toward, deg)
    };

    // ---- Descending aorta to the bifurcation, and the iliacs.
    let d0 = arch[arch.len() - 1];
    let bif = Vec3::new(
        r.random_range(0.0..=8.0),
        d0.y - r.random_range(30.0..=50.0),
        d0.z - l_desc,
    );
    let mid = Vec3::new(
        0.6 * d0.x + 0.4 * bif.x,
        0.8 * d0.y + 0.2 * bif.y,
        0.5 * (d0.z + bif.z),
    );
    let desc = resample(
        &spline(&[
            (d0, -z * (0.5 * l_desc)),
            (mid, (bif - d0) * 0.9),
            (bif, (bif - mid) * 1.2),
        ]),
        1.0,
    );
    let desc_s = arc_lengths(&desc);
    let desc_len = desc_s[desc_s.len() - 1];
    let desc_r = radii_along(
        &desc,
        &[
            (0.0, ar(aorta_d[4])),
            (0.6 * desc_len, ar(aorta_d[5])),
            (desc_len, ar(bif_d)),
        ],
    );
    let half = r.random_range(25.0f64..=35.0).to_radians();
    let iliac = |side: f64, len: f64| -> Vec<Vec3> {
        let dir = Vec3::new(side * half.sin(), -0.15, -half.cos()).normalize();
        let end = bif + dir * len + Vec3::new(side * 8.0, -10.0, 0.0);
        resample(
            &spline(&[
                (bif, (bif - mid).normalize() * (0.5 * len)),
                (end, -z * (0.6 * len)),
            ]),
            1.0,
        )
    };
    let access = iliac(-1.0, r.random_range(80.0..=100.0));
    let contra = iliac(1.0, r.random_range(60.0..=80.0));
    let eia_r = ar(0.7 * cia_d);
    let iliac_r = |p: &[Vec3]| {
        let l = arc_lengths(p)[p.len() - 1];
        radii_along(p, &[(0.0, ar(cia_d)), (0.55 * l, ar(cia_d)), (l, eia_r)])
    };
    let insertion_point = access[access.len() - 1];
    let insertion_dir = (access[access.len() - 2] - insertion_point).normalize();
    branches.push(("iliac_access".into(), access.clone(), iliac_r(&access)));
    branches.push(("iliac_contra".into(), contra.clone(), iliac_r(&contra)));
    branches.push(("aorta_descending".into(), desc, desc_r));

    // ---- Brachiocephalic trunk, subclavians, vertebrals.
    let o_bct = arch[i_bct];
    let gamma = r.random_range(15.0f64..=35.0).to_radians();
    let bct_end = o_bct + Vec3::new(-gamma.sin(), 0.35, gamma.cos()).normalize() * bct_len;
    let bct_dir0 = takeoff_dir(i_bct, takeoff[0], bct_end);
    let bct = resample(
        &spline(&[
            (o_bct, bct_dir0 * (0.8 * bct_len)),
            (bct_end, (bct_end - o_bct).normalize() * (0.8 * bct_len)),
        ]),
        1.0,
    );
    let bct_r = vec![ar(bct_d); bct.len()];
    // The carotid bifurcations lie in a coronal plane level with the LCCA origin (slightly
    // anterior), so the LCCA stays in front of the LSA; the vertebrals run behind them.
    let neck_y = arch[i_lcca].y - r.random_range(0.0..=5.0);
    let subclavian = |start: Vec3, dir0: Vec3, side: f64| -> Vec<Vec3> {
        let up = start + dir0 * 20.0 + z * 5.0;
        let apex = Vec3::new(start.x + side * 35.0, start.y + 10.0, start.z + 25.0);
        let end = Vec3::new(start.x + side * 85.0, start.y + 15.0, start.z - 5.0);
        resample(
            &spline(&[
                (start, dir0 * 25.0),
                (up, (apex - start).normalize() * 30.0),
                (apex, Vec3::new(side, 0.0, 0.0) * 40.0),
                (end, Vec3::new(side, 0.0, -0.6).normalize() * 40.0),
            ]),
            1.0,
        )
    };
    let rsa = subclavian(bct_end, Vec3::new(-1.0, 0.1, 0.25).normalize(), -1.0);
    let lsa_goal = arch[i_lsa] + Vec3::new(40.0, 8.0, 15.0);
    let i_lsa_dir = takeoff_dir(i_lsa, takeoff[2], lsa_goal);
    let lsa = subclavian(arch[i_lsa], i_lsa_dir, 1.0);
    let sub_r = |p: &[Vec3]| {
        let l = arc_lengths(p)[p.len() - 1];
        radii_along(p, &[(0.0, ar(sub_d)), (l, ar(0.75 * sub_d))])
    };

    // ---- Carotids: CCA to the bifurcation, ICA (cervical) + intracranial stub, ECA.
    let mut tortuosity = [0.0; 4];
    let mut skull_z = [0.0; 2];
    let o_lcca;
    let lcca_dir0;
    if arch_type == ArchType::Bovine {
        let i = index_at_arc(&bct, r.random_range(0.25..=0.5) * bct_len);
        o_lcca = bct[i];
        lcca_dir0 = Vec3::new(0.6, 0.2, 0.8).normalize();
    } else {
        o_lcca = arch[i_lcca];
        let goal = o_lcca + Vec3::new(25.0, neck_y - o_lcca.y, 100.0);
        // Perpendicular to the arch (see the module doc for why not Shin's 46.9°).
        lcca_dir0 = takeoff_dir(i_lcca, 90.0, goal);
    }
    for (side_i, (side, name)) in [(-1.0, "R"), (1.0, "L")].into_iter().enumerate() {
        let (start, dir0) = if side < 0.0 {
            (bct_end, (bct_end - o_bct).normalize())
        } else {
            (o_lcca, lcca_dir0)
        };
        let chord = cca_len[side_i] / cca_tort[side_i];
        let lateral = side * r.random_range(25.0..=32.0);
        let dx = lateral - start.x;
        let dy = neck_y - start.y;
        let dz = (chord * chord - dx * dx - dy * dy)
            .max(0.25 * chord * chord)
            .sqrt();
        let bif_pt = start + Vec3::new(dx, dy, dz);
        let base = spline(&[(start, dir0 * (0.5 * chord)), (bif_pt, z * (0.5 * chord))]);
        let chord_dir = (bif_pt - start).normalize();
        let (cca_dense, t_cca) =
            with_tortuosity(&base, cca_tort[side_i], 2.0, 0.0, perpendiculars(chord_dir));
        let cca = resample(&cca_dense, 1.0);
        tortuosity[side_i] = t_cca;
        let cca_r = vec![ar(cca_d); cca.len()];
        let t_end = tangent(&cca, cca.len() - 1);
        let postero_lateral = Vec3::new(side * 0.5, 1.0, 0.0);
        let ica_dir0 = turn(t_end, postero_lateral, ica_angle[side_i]);
        let eca_dir0 = turn(t_end, Vec3::new(-side * 0.4, -1.0, 0.0), eca_angle[side_i]);
        // Cervical ICA to the skull base, ECA trunk towards the face.
        let ica_chord = ica_len[side_i] / ica_tort[side_i];
        let skull =
            bif_pt + Vec3::new(side * 3.0, 0.3 * ica_chord, ica_chord).normalize() * ica_chord;
        let eca_len = r.random_range(50.0..=70.0);
        let eca_chord = eca_len / r.random_range(1.03..=1.12);
        let eca_end =
            bif_pt + Vec3::new(-side * 10.0, -0.5 * eca_chord, eca_chord).normalize() * eca_chord;
        let base = spline(&[
            (bif_pt, ica_dir0 * (0.6 * ica_chord)),
            (skull, z * (0.6 * ica_chord)),
        ]);
        let phase = r.random_range(0.0..=std::f64::consts::TAU);
        let waves = r.random_range(2.0..=3.0);
        // The ICA winds out of the bifurcation plane and bends only away from the ECA.
        let ica_axis = (skull - bif_pt).normalize();
        let away = {
            let v = (skull - bif_pt).normalize() - (eca_end - bif_pt).normalize();
            (v - ica_axis * ica_axis.dot(&v)).normalize()
        };
        let (ica_dense, t_ica) = with_tortuosity(
            &base,
            ica_tort[side_i],
            waves,
            phase,
            (ica_axis.cross(&away).normalize(), away),
        );
        let ica = resample(&ica_dense, 1.0);
        tortuosity[2 + side_i] = t_ica;
        let ica_l = arc_lengths(&ica)[ica.len() - 1];
        let ica_r = radii_along(
            &ica,
            &[
                (0.0, ar(bulb_d)),
                (12.0, ar(bulb_d)),
                (25.0, ar(ica_d)),
                (ica_l, ar(ica_distal_d)),
            ],
        );
        skull_z[side_i] = skull.z;
        // Intracranial stub: petrous bend forward-medially, then the cavernous rise.
        let t_skull = tangent(&ica, ica.len() - 1);
        let petrous = skull + Vec3::new(-side * 8.0, -16.0, 6.0);
        let cavern = petrous + Vec3::new(-side * 2.0, -4.0, 14.0);
        let stub = resample(
            &spline(&[
                (skull, t_skull * 12.0),
                (
                    petrous,
                    Vec3::new(-side * 0.4, -1.0, 0.2).normalize() * 14.0,
                ),
                (cavern, z * 12.0),
            ]),
            1.0,
        );
        let stub_l = arc_lengths(&stub)[stub.len() - 1];
        let stub_r = radii_along(&stub, &[(0.0, ar(4.53)), (stub_l, ar(2.71))]);
        let base = spline(&[
            (bif_pt, eca_dir0 * (0.5 * eca_chord)),
            (eca_end, z * (0.5 * eca_chord)),
        ]);
        let eca_axis = (eca_end - bif_pt).normalize();
        let (eca_dense, _) = with_tortuosity(
            &base,
            eca_len / eca_chord,
            2.0,
            0.0,
            (eca_axis.cross(&away).normalize(), -away),
        );
        let eca = resample(&eca_dense, 1.0);
        let eca_l = arc_lengths(&eca)[eca.len() - 1];
        let eca_r = radii_along(&eca, &[(0.0, ar(eca_d)), (eca_l, ar(0.7 * eca_d))]);
        branches.push((format!("{name}CCA"), cca, cca_r));
        branches.push((format!("{name}ICA"), ica, ica_r));
        branches.push((format!("{name}ICA_intracranial"), stub, stub_r));
        branches.push((format!("{name}ECA"), eca, eca_r));
    }
    // Vertebrals: from the first part of each subclavian, posterior-medially up to the skull.
    for (side_i, (side, name, sub)) in [(-1.0, "RVA", &rsa), (1.0, "LVA", &lsa)]
        .into_iter()
        .enumerate()
    {
        let at_mm = if side > 0.0 {
            normal(r, 33.8, 5.0, 22.0, 45.0)
        } else {
            r.random_range(20.0..=30.0)
        };
        let i = index_at_arc(sub, at_mm);
        let start = sub[i];
        let end = Vec3::new(
            side * r.random_range(10.0..=14.0),
            neck_y + r.random_range(22.0..=30.0),
            skull_z[side_i] + r.random_range(0.0..=10.0),
        );
        // Backwards first (behind the CCA), then up to the C6 transverse foramen and on.
        let back = start + Vec3::new(0.0, 25.0, 12.0);
        let c6 = Vec3::new(side * 20.0, neck_y + 30.0, start.z + 55.0);
        let va = resample(
            &spline(&[
                (start, Vec3::new(0.0, 1.0, 0.3).normalize() * 20.0),
                (back, Vec3::new(0.0, 0.5, 1.0).normalize() * 25.0),
                (c6, z * 40.0),
                (end, z * 40.0),
            ]),
            1.0,
        );
        let va_r = vec![ar(va_d[side_i]); va.len()];
        branches.push((name.into(), va, va_r));
    }
    // The arch is cut 3 mm before each great-vessel origin into the ascending aorta and the
    // arch zones 1-3 (Ishimaru's zones: zone 1 between the BCT and the LCCA, zone 2 between
    // the LCCA and the LSA, zone 3 beyond the LSA), so a device passing an ostium enters
    // another branch: the wrong turn it is (the scripted expert backs out of it).
    let cuts = [
        0,
        i_bct.saturating_sub(3).max(1),
        i_lcca.saturating_sub(3).max(i_bct + 1),
        i_lsa.saturating_sub(3).max(i_lcca + 1),
        arch.len() - 1,
    ];
    for (k, name) in [
        "aorta_ascending",
        "aorta_arch_zone1",
        "aorta_arch_zone2",
        "aorta_arch_zone3",
    ]
    .into_iter()
    .enumerate()
    {
        branches.push((
            name.into(),
            arch[cuts[k]..=cuts[k + 1]].to_vec(),
            arch_r[cuts[k]..=cuts[k + 1]].to_vec(),
        ));
    }
    branches.push(("bct".into(), bct, bct_r));
    let rsa_r = sub_r(&rsa);
    let lsa_r = sub_r(&lsa);
    branches.push(("rsa".into(), rsa, rsa_r));
    branches.push(("lsa".into(), lsa, lsa_r));
    branches.sort_by(|x, y| x.0.cmp(&y.0));

    let ica_len_of = |n: &str| {
        branches
            .iter()
            .find(|b| b.0 == n)
            .map_or(0.0, |b| arc_lengths(&b.1)[b.1.len() - 1])
    };
    let regions = vec![
        ("lica", "LICA", 10.0, ica_len_of("LICA") - 8.0),
        ("rica", "RICA", 10.0, ica_len_of("RICA") - 8.0),
    ];
    let id = format!("gen-{}-s{seed}", arch_type.name());
    GeneratedAnatomy {
        id,
        arch_type,
        seed,
        morphometry: Morphometry {
            male,
            aorta_size_z: zs,
            over_60,
            arch_plane_deg: psi,
            arch_width_mm: width,
            arch_drop_lcca_diameters: k,
            ascending_limb_drop_mm: h_asc,
            descending_limb_drop_mm: h_desc,
            ascending_length_mm: l_asc,
            descending_vertical_mm: l_desc,
            aorta_diameters_mm: aorta_d,
            bifurcation_diameter_mm: bif_d,
            common_iliac_diameter_mm: cia_d,
            bct_length_mm: bct_len,
            bct_diameter_mm: bct_d,
            bct_lsa_spacing_mm: spacing,
            takeoff_deg: takeoff,
            subclavian_diameter_mm: sub_d,
            cca_diameter_mm: cca_d,
            ica_diameter_mm: ica_d,
            ica_bulb_diameter_mm: bulb_d,
            ica_distal_diameter_mm: ica_distal_d,
            eca_diameter_mm: eca_d,
            cca_length_mm: cca_len,
            ica_length_mm: ica_len,
            cca_tortuosity: cca_tort,
            ica_tortuosity: ica_tort,
            ica_angle_deg: ica_angle,
            eca_angle_deg: eca_angle,
            vertebral_diameter_mm: va_d,
        },
        branches,
        regions,
        insertion: (insertion_point, insertion_dir),
        // Turned 30° about z towards the arch plane (as the LAO 30° view of arch angiography):
        // the arch opens while the two carotids stay apart.
        fluoro_deg: (-30.0, 0.0),
        tortuosity,
    }
}

impl GeneratedAnatomy {
    /// The anatomy TOML (same schema as `configs/anatomy/kcl-mt.toml`).
    pub fn toml(&self) -> String {
        let (p, d) = self.insertion;
        let mut s = format!(
            "# Generated by `mtnav anatomy generate --arch-type {t} --seed {seed}` (src/anatomy/generate.rs:\n\
             # morphometric sources in its doc comment; every drawn number in generated.json).\n\
             # Frame: the simulation frame (LPS: +x patient left, +y posterior, +z head). Units: mm, degrees.\n\n\
             id = \"{id}\"\n\
             description = \"Generated aortic arch type {t}, seed {seed}: iliac access to the cervical ICA with ECA and intracranial stub\"\n\
             centerlines = \"centerlines\"\n\
             # Every junction is exact (0 mm gap); free ends stay far from other vessels.\n\
             junction_tolerance_mm = 0.5\n\n\
             [frame]\nremap = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]\n\n\
             [insertion]\n# The distal end of the access iliac, pointing up towards the aorta.\n\
             point_mm = [{:.4}, {:.4}, {:.4}]\ndirection = [{:.6}, {:.6}, {:.6}]\n\n\
             [lumen]\nradius = \"centerline\"\n\n\
             [fluoroscopy]\n# Turned 30 deg about z towards the arch plane (an LAO 30 deg view, as for arch angiography).\n\
             rot_z_deg = {:.3}\nrot_x_deg = {:.3}\n",
            p.x,
            p.y,
            p.z,
            d.x,
            d.y,
            d.z,
            self.fluoro_deg.0,
            self.fluoro_deg.1,
            t = self.arch_type,
            seed = self.seed,
            id = self.id,
        );
        for (name, branch, a0, a1) in &self.regions {
            s.push_str(&format!(
                "\n# Cervical ICA from 10 mm past the bifurcation (beyond the bulb) to 8 mm below the\n\
                 # skull base; 30 points, every third (1, 4, ..., 28) held out, as in kcl-mt.\n\
                 [[target_region]]\nname = \"{name}\"\nbranch = \"{branch}\"\n\
                 arc_start_mm = {a0:.3}\narc_end_mm = {a1:.3}\ncount = 30\ntest_every = 3\ntest_offset = 1\n"
            ));
        }
        s
    }

    /// Writes `out/<id>.toml`, `out/centerlines/*.mrk.json` and `out/generated.json`, after
    /// loading them back with [`Anatomy::load`] and passing every [`check`](check::check).
    /// `out` must not exist or be an empty directory. The files appear together: they are
    /// written to a temporary sibling directory that is renamed to `out` at the end.
    /// Returns the TOML's path.
    pub fn write(&self, out: &Path) -> Result<PathBuf, GenerateError> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| GenerateError::Io { path, source }
        };
        let existing_empty = match std::fs::read_dir(out) {
            Ok(mut entries) => {
                if entries.next().is_some() {
                    return Err(GenerateError::OutNotEmpty {
                        path: out.to_path_buf(),
                    });
                }
                true
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => false,
            Err(_) if out.exists() => {
                return Err(GenerateError::OutNotEmpty {
                    path: out.to_path_buf(),
                });
            }
            Err(e) => return Err(io(out)(e)),
        };
        let name = out
            .file_name()
            .map_or_else(|| "anatomy".into(), |n| n.to_string_lossy().into_owned());
        let parent = out.parent().filter(|p| !p.as_os_str().is_empty());
        let parent = parent.unwrap_or(Path::new("."));
        std::fs::create_dir_all(parent).map_err(io(parent))?;
        let tmp = parent.join(format!(".{name}.tmp-{}", std::process::id()));
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
        }
        let result = self.write_into(&tmp).and_then(|toml| {
            let anatomy = Anatomy::load(&toml)?;
            self.verify(&anatomy)?;
            Ok(())
        });
        if let Err(e) = result {
            let _ = std::fs::remove_dir_all(&tmp);
            return Err(e);
        }
        if existing_empty {
            std::fs::remove_dir(out).map_err(io(out))?;
        }
        std::fs::rename(&tmp, out).map_err(io(out))?;
        Ok(out.join(format!("{}.toml", self.id)))
    }

    fn write_into(&self, dir: &Path) -> Result<PathBuf, GenerateError> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| GenerateError::Io { path, source }
        };
        let cl = dir.join("centerlines");
        std::fs::create_dir_all(&cl).map_err(io(&cl))?;
        for (name, points, radii) in &self.branches {
            let path = cl.join(format!("{name}.mrk.json"));
            let text = serde_json::to_string(&markups_curve_json(name, points, radii))
                .map_err(|e| io(&path)(std::io::Error::other(e)))?;
            crate::atomic::write(&path, text.as_bytes()).map_err(io(&path))?;
        }
        let meta = serde_json::json!({
            "id": self.id,
            "arch_type": self.arch_type,
            "seed": self.seed,
            "generator": "mtnav anatomy generate (src/anatomy/generate.rs)",
            "morphometry": self.morphometry,
            "realised_tortuosity": {
                "RCCA": self.tortuosity[0], "LCCA": self.tortuosity[1],
                "RICA": self.tortuosity[2], "LICA": self.tortuosity[3],
            },
        });
        let path = dir.join("generated.json");
        let text =
            serde_json::to_string_pretty(&meta).map_err(|e| io(&path)(std::io::Error::other(e)))?;
        crate::atomic::write(&path, text.as_bytes()).map_err(io(&path))?;
        let toml = dir.join(format!("{}.toml", self.id));
        crate::atomic::write(&toml, self.toml().as_bytes()).map_err(io(&toml))?;
        Ok(toml)
    }

    /// The loaded anatomy passes every check, is of the requested arch type when measured, and
    /// has exactly the generated tree (no junction found between vessels that do not meet).
    pub fn verify(&self, anatomy: &Anatomy) -> Result<ArchMeasure, GenerateError> {
        let fail = |check: &str, detail: String| GenerateError::Check {
            id: self.id.clone(),
            check: check.into(),
            detail,
        };
        for c in check::check(anatomy, &CheckLimits::default()) {
            if !c.passed {
                return Err(fail(c.name, c.detail));
            }
        }
        let m = check::arch_measure(anatomy)
            .ok_or_else(|| fail("arch type", "aorta_arch / bct / LCCA not found".into()))?;
        if m.class() != self.arch_type.name() {
            return Err(fail(
                "arch type",
                format!(
                    "measured {} (drop {:.1} mm = {:.2} LCCA diameters), generated as {}",
                    m.class(),
                    m.drop_mm,
                    m.ratio,
                    self.arch_type
                ),
            ));
        }
        // Exactly the junctions generated: every branch end that lies on another branch's
        // centreline joins it with a 0 mm gap, and no other pair of vessels is joined.
        let on_other = |name: &str, p: &Vec3| {
            self.branches
                .iter()
                .any(|(n, pts, _)| n != name && pts.iter().any(|q| (q - p).norm() < 1e-6))
        };
        let expected = self
            .branches
            .iter()
            .map(|(n, pts, _)| {
                usize::from(on_other(n, &pts[0])) + usize::from(on_other(n, &pts[pts.len() - 1]))
            })
            .sum::<usize>();
        let worst = anatomy
            .junctions
            .iter()
            .map(|j| j.gap_mm)
            .fold(0.0, f64::max);
        if anatomy.junctions.len() != expected || worst > 1e-3 {
            return Err(fail(
                "junctions",
                format!(
                    "{} junctions found (largest gap {worst:.3} mm), {expected} generated",
                    anatomy.junctions.len()
                ),
            ));
        }
        Ok(m)
    }
}
