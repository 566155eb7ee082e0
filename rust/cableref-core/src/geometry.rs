//! Robot geometry: cables with swivelling pulleys, length limits, workspace box; loading and
//! validation of the robot file (docs/DESIGN.md, "Robot file").

use nalgebra::{Matrix3, Vector3};
use toml::{Table, Value};

use crate::error::{Error, Result};

/// One cable: from base point `A_i` (on its pulley, in H_O) to platform point `b_i` (in H_P).
#[derive(Debug, Clone, PartialEq)]
pub struct Cable {
    /// `A_i` in H_O: where the cable first touches its pulley.
    pub base: Vector3<f64>,
    /// `b_i` in H_P.
    pub platform: Vector3<f64>,
    /// Pulley radius `r_p` (m); 0 is a point anchor (paper eq. 1).
    pub pulley_radius: f64,
    /// Pulley frame `R_A = [x_A y_A z_A]` in H_O: `z_A` the swivel axis, `x_A` zero swivel.
    pub pulley_frame: Matrix3<f64>,
    /// Allowed cable length `[min, max]` (m).
    pub length_limits: [f64; 2],
}

/// An axis-aligned box for the platform reference point, in H_O.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Workspace {
    pub min: Vector3<f64>,
    pub max: Vector3<f64>,
}

impl Workspace {
    /// The first coordinate of `r` outside the box, as `(axis, value)`.
    pub fn violation(&self, r: &Vector3<f64>) -> Option<(usize, f64)> {
        (0..3).find_map(|k| (r[k] < self.min[k] || r[k] > self.max[k]).then_some((k, r[k])))
    }

    pub fn center(&self) -> Vector3<f64> {
        (self.min + self.max) * 0.5
    }
}

/// A CDPR: at least 6 cables, an optional workspace box and platform mass.
#[derive(Debug, Clone, PartialEq)]
pub struct Robot {
    pub name: String,
    pub cables: Vec<Cable>,
    pub workspace: Option<Workspace>,
    pub mass: Option<f64>,
}

/// The description of one cable as given by a user, before validation.
#[derive(Debug, Clone, PartialEq)]
pub struct CableSpec {
    pub base: [f64; 3],
    pub platform: [f64; 3],
    pub pulley_radius: f64,
    pub pulley_axis: [f64; 3],
    pub pulley_ref: [f64; 3],
    pub length_limits: [f64; 2],
}

fn finite3(field: &str, v: [f64; 3]) -> Result<Vector3<f64>> {
    if let Some(k) = v.iter().position(|x| !x.is_finite()) {
        return Err(Error::Config(format!(
            "{field}[{k}]: not a finite number ({})",
            v[k]
        )));
    }
    Ok(Vector3::from(v))
}

impl Cable {
    /// Validate one cable; `field` is its path in the robot file, e.g. `cables[3]`.
    pub fn new(field: &str, s: &CableSpec) -> Result<Cable> {
        let base = finite3(&format!("{field}.base"), s.base)?;
        let platform = finite3(&format!("{field}.platform"), s.platform)?;
        let axis = finite3(&format!("{field}.pulley_axis"), s.pulley_axis)?;
        let reference = finite3(&format!("{field}.pulley_ref"), s.pulley_ref)?;
        let r_p = s.pulley_radius;
        if !r_p.is_finite() || r_p < 0.0 {
            return Err(Error::Config(format!(
                "{field}.pulley_radius: must be a finite number >= 0, got {r_p}"
            )));
        }
        let n = axis.norm();
        if n < 1e-9 {
            return Err(Error::Config(format!(
                "{field}.pulley_axis: must be non-zero"
            )));
        }
        let z = axis / n;
        // Zero swivel direction, made orthogonal to the axis (docs/DESIGN.md).
        let x_raw = reference - z * reference.dot(&z);
        if x_raw.norm() < 1e-6 * reference.norm().max(1e-300) || reference.norm() < 1e-9 {
            return Err(Error::Config(format!(
                "{field}.pulley_ref: must be non-zero and not parallel to pulley_axis"
            )));
        }
        let x = x_raw.normalize();
        let y = z.cross(&x);
        let [lo, hi] = s.length_limits;
        if !lo.is_finite() || !hi.is_finite() || lo < 0.0 || lo >= hi {
            return Err(Error::Config(format!(
                "{field}.length_limits: need finite 0 <= min < max, got [{lo}, {hi}]"
            )));
        }
        Ok(Cable {
            base,
            platform,
            pulley_radius: r_p,
            pulley_frame: Matrix3::from_columns(&[x, y, z]),
            length_limits: [lo, hi],
        })
    }

    /// The swivel axis `z_A` in H_O.
    pub fn pulley_axis(&self) -> Vector3<f64> {
        self.pulley_frame.column(2).into_owned()
    }

    /// The zero-swivel direction `x_A` in H_O (orthogonalised).
    pub fn pulley_ref(&self) -> Vector3<f64> {
        self.pulley_frame.column(0).into_owned()
    }
}

impl Robot {
    /// Build and validate a robot from cable descriptions.
    pub fn new(
        name: &str,
        cables: &[CableSpec],
        workspace: Option<([f64; 3], [f64; 3])>,
        mass: Option<f64>,
    ) -> Result<Robot> {
        if cables.len() < 6 {
            return Err(Error::Config(format!(
                "cables: a robot needs at least 6 cables, got {}",
                cables.len()
            )));
        }
        let cables = cables
            .iter()
            .enumerate()
            .map(|(i, s)| Cable::new(&format!("cables[{i}]"), s))
            .collect::<Result<Vec<_>>>()?;
        let workspace = match workspace {
            None => None,
            Some((lo, hi)) => {
                let min = finite3("workspace.min", lo)?;
                let max = finite3("workspace.max", hi)?;
                if let Some(k) = (0..3).find(|&k| min[k] >= max[k]) {
                    return Err(Error::Config(format!(
                        "workspace: min[{k}] = {} must be below max[{k}] = {}",
                        min[k], max[k]
                    )));
                }
                Some(Workspace { min, max })
            }
        };
        if let Some(m) = mass {
            if !m.is_finite() || m <= 0.0 {
                return Err(Error::Config(format!(
                    "platform.mass: must be a finite number > 0, got {m}"
                )));
            }
        }
        Ok(Robot {
            name: name.to_string(),
            cables,
            workspace,
            mass,
        })
    }

    /// Parse and validate a robot file (TOML text).
    pub fn from_toml_str(text: &str) -> Result<Robot> {
        let table: Table = text
            .parse()
            .map_err(|e: toml::de::Error| Error::Config(toml_error(text, &e)))?;
        reject_unknown("", &table, &["name", "platform", "cables", "workspace"])?;
        let name = match table.get("name") {
            None => "robot".to_string(),
            Some(Value::String(s)) => s.clone(),
            Some(_) => return Err(Error::Config("name: must be a string".into())),
        };
        let mass = match table.get("platform") {
            None => None,
            Some(Value::Table(t)) => {
                reject_unknown("platform", t, &["mass"])?;
                t.get("mass")
                    .map(|v| number("platform.mass", v))
                    .transpose()?
            }
            Some(_) => return Err(Error::Config("platform: must be a table".into())),
        };
        let cables = match table.get("cables") {
            None => {
                return Err(Error::Config(
                    "cables: missing (one [[cables]] table per cable)".into(),
                ))
            }
            Some(Value::Array(a)) => a,
            Some(_) => {
                return Err(Error::Config(
                    "cables: must be an array of tables ([[cables]])".into(),
                ))
            }
        };
        let specs = cables
            .iter()
            .enumerate()
            .map(|(i, v)| {
                let f = format!("cables[{i}]");
                let t = v
                    .as_table()
                    .ok_or_else(|| Error::Config(format!("{f}: must be a table")))?;
                cable_spec(&f, t)
            })
            .collect::<Result<Vec<_>>>()?;
        refuse_duplicate_anchors(&specs)?;
        let workspace = match table.get("workspace") {
            None => None,
            Some(Value::Table(t)) => {
                reject_unknown("workspace", t, &["min", "max"])?;
                Some((
                    vec3("workspace.min", required("workspace", t, "min")?)?,
                    vec3("workspace.max", required("workspace", t, "max")?)?,
                ))
            }
            Some(_) => return Err(Error::Config("workspace: must be a table".into())),
        };
        Robot::new(&name, &specs, workspace, mass)
    }

    pub fn n_cables(&self) -> usize {
        self.cables.len()
    }

    /// A default FK guess: the workspace centre, or the centroid of the base points.
    pub fn default_guess(&self) -> [f64; 6] {
        let c = match &self.workspace {
            Some(w) => w.center(),
            None => {
                self.cables.iter().map(|c| c.base).sum::<Vector3<f64>>() / self.cables.len() as f64
            }
        };
        [c.x, c.y, c.z, 0.0, 0.0, 0.0]
    }
}

/// One line (the parser's own message draws the line with a caret below it): every input error
/// is one line on the command line.
fn toml_error(text: &str, e: &toml::de::Error) -> String {
    let msg = e.message().trim().replace('\n', " ");
    match e.span() {
        Some(span) => {
            let before = &text.as_bytes()[..span.start.min(text.len())];
            let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
            let col = before.iter().rev().take_while(|&&b| b != b'\n').count() + 1;
            format!("robot file: invalid TOML at line {line}, column {col}: {msg}")
        }
        None => format!("robot file: invalid TOML: {msg}"),
    }
}

/// Two cables of a robot file on one base point are a copy-paste slip, not a design: refused.
/// (Checked for files only: `Robot::new` keeps accepting synthetic robots, such as the test
/// robots of six cables on one pulley.)
fn refuse_duplicate_anchors(specs: &[CableSpec]) -> Result<()> {
    // 1 um: far below any real anchor spacing, far above the rounding of typed coordinates.
    const TOL: f64 = 1e-6;
    for (j, b) in specs.iter().enumerate() {
        for (i, a) in specs[..j].iter().enumerate() {
            let d = (Vector3::from(a.base) - Vector3::from(b.base)).norm();
            if d < TOL {
                return Err(Error::Config(format!(
                    "cables[{j}].base: the same anchor as cables[{i}].base ({:?}); \
                     each cable needs its own base point",
                    b.base
                )));
            }
        }
    }
    Ok(())
}

fn reject_unknown(path: &str, t: &Table, allowed: &[&str]) -> Result<()> {
    for k in t.keys() {
        if !allowed.contains(&k.as_str()) {
            let p = if path.is_empty() {
                k.clone()
            } else {
                format!("{path}.{k}")
            };
            return Err(Error::Config(format!(
                "{p}: unknown key (allowed here: {})",
                allowed.join(", ")
            )));
        }
    }
    Ok(())
}

fn required<'a>(path: &str, t: &'a Table, key: &str) -> Result<&'a Value> {
    t.get(key)
        .ok_or_else(|| Error::Config(format!("{path}.{key}: missing")))
}

fn number(field: &str, v: &Value) -> Result<f64> {
    let x = match v {
        Value::Float(f) => *f,
        Value::Integer(i) => *i as f64,
        _ => return Err(Error::Config(format!("{field}: must be a number"))),
    };
    if !x.is_finite() {
        return Err(Error::Config(format!("{field}: not a finite number ({x})")));
    }
    Ok(x)
}

fn numbers<const N: usize>(field: &str, v: &Value) -> Result<[f64; N]> {
    let a = v
        .as_array()
        .ok_or_else(|| Error::Config(format!("{field}: must be an array of {N} numbers")))?;
    if a.len() != N {
        return Err(Error::Config(format!(
            "{field}: must have {N} numbers, got {}",
            a.len()
        )));
    }
    let mut out = [0.0; N];
    for (k, x) in a.iter().enumerate() {
        out[k] = number(&format!("{field}[{k}]"), x)?;
    }
    Ok(out)
}

fn vec3(field: &str, v: &Value) -> Result<[f64; 3]> {
    numbers::<3>(field, v)
}

fn cable_spec(f: &str, t: &Table) -> Result<CableSpec> {
    reject_unknown(
        f,
        t,
        &[
            "base",
            "platform",
            "pulley_radius",
            "pulley_axis",
            "pulley_ref",
            "length_limits",
        ],
    )?;
    // Required, never defaulted: a forgotten radius would silently mean a point anchor, an error
    // of r_p * beta in the cable length (86 mm on one IPAnema 3 cable). 0 says "point anchor".
    let pulley_radius = number(
        &format!("{f}.pulley_radius"),
        t.get("pulley_radius").ok_or_else(|| {
            Error::Config(format!(
                "{f}.pulley_radius: missing (the pulley radius in m; 0 for a point anchor)"
            ))
        })?,
    )?;
    // A point anchor needs no pulley frame; a pulley does (its swivel axis and zero direction).
    let axis_ref = |key: &str, default: [f64; 3]| -> Result<[f64; 3]> {
        match t.get(key) {
            Some(v) => vec3(&format!("{f}.{key}"), v),
            None if pulley_radius == 0.0 => Ok(default),
            None => Err(Error::Config(format!(
                "{f}.{key}: missing (needed when pulley_radius > 0)"
            ))),
        }
    };
    Ok(CableSpec {
        base: vec3(&format!("{f}.base"), required(f, t, "base")?)?,
        platform: vec3(&format!("{f}.platform"), required(f, t, "platform")?)?,
        pulley_radius,
        pulley_axis: axis_ref("pulley_axis", [0.0, 0.0, 1.0])?,
        pulley_ref: axis_ref("pulley_ref", [1.0, 0.0, 0.0])?,
        length_limits: numbers::<2>(
            &format!("{f}.length_limits"),
            required(f, t, "length_limits")?,
        )?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ipanema_text() -> String {
        std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../examples/robots/ipanema3.toml"
        ))
        .unwrap()
    }

    fn config_message(r: Result<Robot>) -> String {
        match r {
            Err(Error::Config(m)) => m,
            other => panic!("expected a config error, got {other:?}"),
        }
    }

    #[test]
    fn toml_errors_are_one_line() {
        let deep = format!("a = {}{}", "[".repeat(10_000), "]".repeat(10_000));
        for text in ["name = 'x'\n[[cables]\n", "a = ", deep.as_str()] {
            let m = config_message(Robot::from_toml_str(text));
            assert!(m.starts_with("robot file: invalid TOML"), "{m}");
            assert!(!m.contains('\n'), "{m}");
        }
    }

    #[test]
    fn pulley_radius_is_required() {
        let text = ipanema_text().replacen("pulley_radius = 0.10", "", 1);
        let m = config_message(Robot::from_toml_str(&text));
        assert!(m.starts_with("cables[0].pulley_radius: missing"), "{m}");
    }

    #[test]
    fn duplicate_anchors_are_refused() {
        let text = ipanema_text();
        let first = text
            .lines()
            .find(|l| l.trim_start().starts_with("base ="))
            .unwrap()
            .to_string();
        let second = text
            .lines()
            .filter(|l| l.trim_start().starts_with("base ="))
            .nth(1)
            .unwrap()
            .to_string();
        let m = config_message(Robot::from_toml_str(&text.replacen(&second, &first, 1)));
        assert!(
            m.starts_with("cables[1].base: the same anchor as cables[0].base"),
            "{m}"
        );
    }
}
