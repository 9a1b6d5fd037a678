//! Minimal Wavefront OBJ loader for triangle surfaces: `v x y z` and `f a b c` (any of the
//! `a`, `a/t`, `a//n`, `a/t/n` forms, 1-based or negative indices; polygons are fanned).

use std::path::Path;

use super::{AnatomyError, Vec3};

/// A triangle mesh: vertices (mm, file frame) and triangles as vertex indices.
#[derive(Debug, Clone)]
pub struct TriangleMesh {
    pub vertices: Vec<Vec3>,
    pub triangles: Vec<[u32; 3]>,
}

/// Reads an OBJ mesh; a malformed line is reported with its line number.
pub fn load_obj(path: &Path) -> Result<TriangleMesh, AnatomyError> {
    let text = std::fs::read_to_string(path).map_err(|source| AnatomyError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_obj(path, &text)
}

fn parse_obj(path: &Path, text: &str) -> Result<TriangleMesh, AnatomyError> {
    let bad = |line: usize, cause: String| AnatomyError::Obj {
        path: path.to_path_buf(),
        line,
        cause,
    };
    let mut vertices = Vec::new();
    let mut faces: Vec<(usize, Vec<i64>)> = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line_no = n + 1;
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => {
                let mut xyz = [0.0; 3];
                for (k, c) in xyz.iter_mut().enumerate() {
                    let tok = it.next().ok_or_else(|| {
                        bad(line_no, format!("vertex has {k} coordinates, need 3"))
                    })?;
                    *c = tok
                        .parse::<f64>()
                        .ok()
                        .filter(|x| x.is_finite())
                        .ok_or_else(|| {
                            bad(
                                line_no,
                                format!("vertex coordinate `{tok}` is not a finite number"),
                            )
                        })?;
                }
                vertices.push(Vec3::new(xyz[0], xyz[1], xyz[2]));
            }
            Some("f") => {
                let mut idx = Vec::new();
                for tok in it {
                    let first = tok.split('/').next().unwrap_or("");
                    let i = first.parse::<i64>().map_err(|_| {
                        bad(line_no, format!("face index `{tok}` is not an integer"))
                    })?;
                    idx.push(i);
                }
                if idx.len() < 3 {
                    return Err(bad(
                        line_no,
                        format!("face has {} vertices, need at least 3", idx.len()),
                    ));
                }
                faces.push((line_no, idx));
            }
            _ => {}
        }
    }
    if vertices.is_empty() {
        return Err(AnatomyError::Invalid {
            path: path.to_path_buf(),
            cause: "OBJ has no vertices".into(),
        });
    }
    let nv = vertices.len() as i64;
    let mut triangles = Vec::with_capacity(faces.len());
    for (line_no, idx) in faces {
        let resolve = |i: i64| -> Result<u32, AnatomyError> {
            let zero_based = if i > 0 { i - 1 } else { nv + i };
            if i == 0 || zero_based < 0 || zero_based >= nv {
                return Err(bad(
                    line_no,
                    format!("face index {i} out of range (1..={nv})"),
                ));
            }
            Ok(zero_based as u32)
        };
        let a = resolve(idx[0])?;
        for w in idx[1..].windows(2) {
            triangles.push([a, resolve(w[0])?, resolve(w[1])?]);
        }
    }
    if triangles.is_empty() {
        return Err(AnatomyError::Invalid {
            path: path.to_path_buf(),
            cause: "OBJ has no faces".into(),
        });
    }
    Ok(TriangleMesh {
        vertices,
        triangles,
    })
}
