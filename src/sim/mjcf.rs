//! MJCF (MuJoCo's XML model format) for the humanoid: a writer, and a small reader of our own for
//! the subset the writer produces, so the rapier side is built from the very file MuJoCo loads.
//!
//! PD law in the file: each ball joint's `stiffness` and `damping` are the PD gains (MuJoCo applies
//! them as an implicit joint spring toward `springref`, which the peer benchmark moves to the PD
//! target); torque limits are `<custom><numeric name="torque_limit:JOINT">` entries (N·m per axis).
//! Floats are written in Rust's shortest round-trip form, so reading gives back the same bits.

use super::humanoid::{BodyDesc, Geom, HumanoidDesc, Inertial, JointGains};
use crate::motion::skeleton::{JOINT_NAMES, NUM_JOINTS};
use anyhow::{anyhow, bail, ensure, Context, Result};
use glam::Vec3;
use std::fmt::Write as _;

/// Physics step the model is written for (s): 120 Hz.
pub const TIMESTEP_S: f32 = 1.0 / 120.0;
/// Friction coefficient of every geom (and the floor).
pub const FRICTION: f32 = 1.0;
const TORQUE_LIMIT_PREFIX: &str = "torque_limit:";

/// The MJCF document of a humanoid, with a floor plane.
pub fn write(h: &HumanoidDesc) -> String {
    let mut out = String::new();
    out.push_str("<mujoco model=\"hoi-gpu-humanoid\">\n");
    out.push_str("  <!-- written by `hoi-gpu export mjcf`: metres, kilograms, seconds, z up. Ball-joint stiffness/damping\n");
    out.push_str("       are the PD gains (N m/rad, N m s/rad); the PD target is the spring reference (qpos_spring). -->\n");
    out.push_str("  <compiler angle=\"radian\" inertiafromgeom=\"false\"/>\n");
    let _ = writeln!(out, "  <option timestep=\"{TIMESTEP_S}\" gravity=\"0 0 -9.81\" integrator=\"implicitfast\"/>");
    // Humanoid geoms: contype 1, conaffinity 2; floor: contype 2, conaffinity 1. Two geoms touch if
    // one's contype meets the other's conaffinity, so the body never collides with itself.
    let _ = writeln!(out, "  <default>\n    <geom contype=\"1\" conaffinity=\"2\" condim=\"3\" friction=\"{FRICTION} 0.005 0.0001\"/>\n  </default>");
    out.push_str("  <custom>\n");
    for b in &h.bodies {
        if let Some(g) = b.joint {
            let _ = writeln!(out, "    <numeric name=\"{TORQUE_LIMIT_PREFIX}{}\" data=\"{}\"/>", b.name, g.torque_limit);
        }
    }
    out.push_str("  </custom>\n  <worldbody>\n");
    out.push_str("    <geom name=\"floor\" type=\"plane\" size=\"50 50 0.1\" contype=\"2\" conaffinity=\"1\"/>\n");
    write_body(&mut out, h, 0, 2);
    out.push_str("  </worldbody>\n</mujoco>\n");
    out
}

fn v3(v: Vec3) -> String {
    format!("{} {} {}", v.x, v.y, v.z)
}

fn write_body(out: &mut String, h: &HumanoidDesc, j: usize, depth: usize) {
    let pad = "  ".repeat(depth);
    let b = &h.bodies[j];
    let _ = writeln!(out, "{pad}<body name=\"{}\" pos=\"{}\">", b.name, v3(b.offset));
    match b.joint {
        None => {
            let _ = writeln!(out, "{pad}  <freejoint name=\"root\"/>");
        }
        Some(g) => {
            let _ = writeln!(out, "{pad}  <joint name=\"{}\" type=\"ball\" stiffness=\"{}\" damping=\"{}\" armature=\"{}\"/>", b.name, g.stiffness, g.damping, g.armature);
        }
    }
    let i = &b.inertial;
    let [xx, yy, zz, xy, xz, yz] = i.inertia;
    let _ = writeln!(out, "{pad}  <inertial pos=\"{}\" mass=\"{}\" fullinertia=\"{xx} {yy} {zz} {xy} {xz} {yz}\"/>", v3(i.com), i.mass_kg);
    for (k, g) in b.geoms.iter().enumerate() {
        let name = format!("{}_{k}", b.name);
        let _ = match *g {
            Geom::Sphere { center, radius } => writeln!(out, "{pad}  <geom name=\"{name}\" type=\"sphere\" pos=\"{}\" size=\"{radius}\"/>", v3(center)),
            Geom::Capsule { from, to, radius } => {
                writeln!(out, "{pad}  <geom name=\"{name}\" type=\"capsule\" fromto=\"{} {}\" size=\"{radius}\"/>", v3(from), v3(to))
            }
            Geom::Box { center, half_extents } => {
                writeln!(out, "{pad}  <geom name=\"{name}\" type=\"box\" pos=\"{}\" size=\"{}\"/>", v3(center), v3(half_extents))
            }
        };
    }
    for child in (0..h.bodies.len()).filter(|&c| h.bodies[c].parent == Some(j)) {
        write_body(out, h, child, depth + 1);
    }
    let _ = writeln!(out, "{pad}</body>");
}

/// Reads a humanoid back from MJCF text as [`write`] produces it. Bodies are matched to the DATA.md
/// joints by name; anything missing or malformed is an error naming the element.
pub fn read(text: &str) -> Result<HumanoidDesc> {
    let root = xml::parse(text).context("MJCF is not well-formed XML")?;
    ensure!(root.name == "mujoco", "MJCF root element is <{}>, expected <mujoco>", root.name);
    let limits = torque_limits(&root)?;
    let world = root.child("worldbody").ok_or_else(|| anyhow!("MJCF has no <worldbody>"))?;
    let bodies: Vec<&xml::Element> = world.children.iter().filter(|e| e.name == "body").collect();
    ensure!(bodies.len() == 1, "MJCF <worldbody> must hold exactly one <body> (the pelvis), found {}", bodies.len());
    let mut slots: Vec<Option<BodyDesc>> = vec![None; NUM_JOINTS];
    read_body(bodies[0], None, &limits, &mut slots)?;
    let bodies = slots
        .into_iter()
        .enumerate()
        .map(|(j, b)| b.ok_or_else(|| anyhow!("MJCF has no body named {:?}", JOINT_NAMES[j])))
        .collect::<Result<Vec<_>>>()?;
    Ok(HumanoidDesc { bodies })
}

fn torque_limits(root: &xml::Element) -> Result<Vec<(String, f32)>> {
    let Some(custom) = root.child("custom") else { return Ok(Vec::new()) };
    custom
        .children
        .iter()
        .filter(|e| e.name == "numeric")
        .filter_map(|e| e.attr("name").and_then(|n| n.strip_prefix(TORQUE_LIMIT_PREFIX)).map(|joint| (joint, e)))
        .map(|(joint, e)| Ok((joint.to_string(), floats::<1>(e, "data")?[0])))
        .collect()
}

fn read_body(e: &xml::Element, parent: Option<usize>, limits: &[(String, f32)], slots: &mut [Option<BodyDesc>]) -> Result<()> {
    let name = e.attr("name").ok_or_else(|| anyhow!("a <body> has no name"))?;
    let j = JOINT_NAMES.iter().position(|n| *n == name).ok_or_else(|| anyhow!("body {name:?} is not one of the 24 joints of DATA.md"))?;
    ensure!(slots[j].is_none(), "body {name:?} appears twice");
    let ctx = || format!("body {name:?}");
    let offset = Vec3::from_array(floats::<3>(e, "pos").with_context(ctx)?);
    let joint = match (parent, e.child("joint"), e.child("freejoint")) {
        (None, None, Some(_)) => None,
        (Some(_), Some(jt), None) => {
            ensure!(jt.attr("type") == Some("ball"), "body {name:?}: joint type {:?}, expected ball", jt.attr("type"));
            let torque_limit = limits
                .iter()
                .find(|(n, _)| n == name)
                .map(|(_, l)| *l)
                .ok_or_else(|| anyhow!("joint {name:?} has no <numeric name=\"{TORQUE_LIMIT_PREFIX}{name}\"> torque limit"))?;
            let value = |key: &str| floats::<1>(jt, key).map(|v| v[0]).with_context(ctx);
            Some(JointGains { stiffness: value("stiffness")?, damping: value("damping")?, torque_limit, armature: value("armature")? })
        }
        _ => bail!("body {name:?}: the root needs a <freejoint>, every other body one ball <joint>"),
    };
    let inertial = e.child("inertial").ok_or_else(|| anyhow!("body {name:?} has no <inertial>"))?;
    let inertial = Inertial {
        mass_kg: floats::<1>(inertial, "mass").with_context(ctx)?[0],
        com: Vec3::from_array(floats::<3>(inertial, "pos").with_context(ctx)?),
        inertia: floats::<6>(inertial, "fullinertia").with_context(ctx)?,
    };
    let geoms = e.children.iter().filter(|g| g.name == "geom").map(read_geom).collect::<Result<Vec<_>>>().with_context(ctx)?;
    slots[j] = Some(BodyDesc { name: name.to_string(), parent, offset, geoms, inertial, joint });
    for child in e.children.iter().filter(|c| c.name == "body") {
        read_body(child, Some(j), limits, slots)?;
    }
    Ok(())
}

fn read_geom(g: &xml::Element) -> Result<Geom> {
    match g.attr("type") {
        Some("sphere") => Ok(Geom::Sphere { center: Vec3::from_array(floats::<3>(g, "pos")?), radius: floats::<1>(g, "size")?[0] }),
        Some("capsule") => {
            let f = floats::<6>(g, "fromto")?;
            Ok(Geom::Capsule { from: Vec3::new(f[0], f[1], f[2]), to: Vec3::new(f[3], f[4], f[5]), radius: floats::<1>(g, "size")?[0] })
        }
        Some("box") => Ok(Geom::Box { center: Vec3::from_array(floats::<3>(g, "pos")?), half_extents: Vec3::from_array(floats::<3>(g, "size")?) }),
        other => bail!("geom type {other:?} is not supported (sphere, capsule, box)"),
    }
}

/// Exactly `N` whitespace-separated floats in attribute `key`.
fn floats<const N: usize>(e: &xml::Element, key: &str) -> Result<[f32; N]> {
    let text = e.attr(key).ok_or_else(|| anyhow!("<{}> lacks attribute {key:?}", e.name))?;
    let values = text
        .split_whitespace()
        .map(|t| t.parse::<f32>().map_err(|_| anyhow!("<{}> {key}=\"{text}\": {t:?} is not a number", e.name)))
        .collect::<Result<Vec<f32>>>()?;
    ensure!(values.iter().all(|v| v.is_finite()), "<{}> {key}=\"{text}\" holds a non-finite number", e.name);
    values.try_into().map_err(|v: Vec<f32>| anyhow!("<{}> {key}=\"{text}\" has {} numbers, expected {N}", e.name, v.len()))
}

/// A minimal XML reader: elements, attributes, comments and the `<?xml?>` declaration; no entities
/// beyond the five predefined ones, no CDATA, no DTD (MJCF files do not need them).
pub mod xml {
    use anyhow::{anyhow, bail, Result};

    #[derive(Debug, Clone, PartialEq)]
    pub struct Element {
        pub name: String,
        pub attrs: Vec<(String, String)>,
        pub children: Vec<Element>,
    }

    impl Element {
        pub fn attr(&self, key: &str) -> Option<&str> {
            self.attrs.iter().find(|(k, _)| k == key).map(|(_, v)| v.as_str())
        }
        pub fn child(&self, name: &str) -> Option<&Element> {
            self.children.iter().find(|c| c.name == name)
        }
    }

    /// Parses a document with one root element.
    pub fn parse(text: &str) -> Result<Element> {
        let mut p = Parser { s: text.as_bytes(), i: 0 };
        p.skip_misc()?;
        let root = p.element()?;
        p.skip_misc()?;
        if p.i < p.s.len() {
            bail!("{}: content after the root element", p.location());
        }
        Ok(root)
    }

    struct Parser<'a> {
        s: &'a [u8],
        i: usize,
    }

    impl Parser<'_> {
        fn location(&self) -> String {
            let line = self.s[..self.i.min(self.s.len())].iter().filter(|&&c| c == b'\n').count() + 1;
            format!("line {line}")
        }
        fn starts(&self, pat: &str) -> bool {
            self.s[self.i..].starts_with(pat.as_bytes())
        }
        fn skip_ws(&mut self) {
            while self.i < self.s.len() && self.s[self.i].is_ascii_whitespace() {
                self.i += 1;
            }
        }
        fn skip_past(&mut self, end: &str) -> Result<()> {
            let at = self.s[self.i..].windows(end.len()).position(|w| w == end.as_bytes()).ok_or_else(|| anyhow!("{}: unterminated, expected {end:?}", self.location()))?;
            self.i += at + end.len();
            Ok(())
        }
        /// Whitespace, comments and processing instructions.
        fn skip_misc(&mut self) -> Result<()> {
            loop {
                self.skip_ws();
                if self.starts("<!--") {
                    self.skip_past("-->")?;
                } else if self.starts("<?") {
                    self.skip_past("?>")?;
                } else {
                    return Ok(());
                }
            }
        }
        fn name(&mut self) -> Result<String> {
            let start = self.i;
            while self.i < self.s.len() && (self.s[self.i].is_ascii_alphanumeric() || b"_-:.".contains(&self.s[self.i])) {
                self.i += 1;
            }
            if start == self.i {
                bail!("{}: expected a name", self.location());
            }
            Ok(String::from_utf8_lossy(&self.s[start..self.i]).into_owned())
        }
        fn expect(&mut self, c: u8) -> Result<()> {
            if self.s.get(self.i) != Some(&c) {
                bail!("{}: expected {:?}", self.location(), c as char);
            }
            self.i += 1;
            Ok(())
        }
        fn element(&mut self) -> Result<Element> {
            self.expect(b'<')?;
            let name = self.name()?;
            let mut attrs = Vec::new();
            loop {
                self.skip_ws();
                if self.starts("/>") {
                    self.i += 2;
                    return Ok(Element { name, attrs, children: Vec::new() });
                }
                if self.starts(">") {
                    self.i += 1;
                    break;
                }
                let key = self.name()?;
                self.skip_ws();
                self.expect(b'=')?;
                self.skip_ws();
                let quote = *self.s.get(self.i).ok_or_else(|| anyhow!("{}: unexpected end in <{name}>", self.location()))?;
                if quote != b'"' && quote != b'\'' {
                    bail!("{}: attribute {key} of <{name}> is not quoted", self.location());
                }
                self.i += 1;
                let start = self.i;
                while self.i < self.s.len() && self.s[self.i] != quote {
                    self.i += 1;
                }
                let raw = String::from_utf8_lossy(&self.s[start..self.i]).into_owned();
                self.expect(quote)?;
                attrs.push((key, unescape(&raw)));
            }
            let mut children = Vec::new();
            loop {
                self.skip_misc()?;
                if self.i >= self.s.len() {
                    bail!("{}: <{name}> is never closed", self.location());
                }
                if self.starts("</") {
                    self.i += 2;
                    let close = self.name()?;
                    if close != name {
                        bail!("{}: </{close}> closes <{name}>", self.location());
                    }
                    self.skip_ws();
                    self.expect(b'>')?;
                    return Ok(Element { name, attrs, children });
                }
                if self.starts("<") {
                    children.push(self.element()?);
                } else {
                    // Text content is not used by MJCF elements we read: skip it.
                    while self.i < self.s.len() && self.s[self.i] != b'<' {
                        self.i += 1;
                    }
                }
            }
        }
    }

    fn unescape(s: &str) -> String {
        s.replace("&lt;", "<").replace("&gt;", ">").replace("&quot;", "\"").replace("&apos;", "'").replace("&amp;", "&")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::skeleton::{BodyShape, Skeleton};

    #[test]
    fn round_trip_gives_the_same_description() {
        for shape in [BodyShape::default(), BodyShape { height_m: 1.83, leg: 1.04, arm: 0.97, width: 1.05 }] {
            let h = HumanoidDesc::from_skeleton(&Skeleton::from_shape(shape));
            let back = read(&write(&h)).expect("our own MJCF reads back");
            assert_eq!(back, h);
        }
    }

    #[test]
    fn xml_reader_handles_comments_nesting_and_quotes() {
        let e = xml::parse("<?xml version='1.0'?>\n<!-- c --><a x='1 2' y=\"&lt;b&gt;\"><b/><!-- d --><c>text<d z=\"3\"/></c></a>").expect("valid");
        assert_eq!(e.attr("x"), Some("1 2"));
        assert_eq!(e.attr("y"), Some("<b>"));
        assert_eq!(e.children.len(), 2);
        assert_eq!(e.child("c").and_then(|c| c.child("d")).and_then(|d| d.attr("z")), Some("3"));
    }

    #[test]
    fn bad_documents_give_errors_that_say_what_is_wrong() {
        let err = |t: &str| format!("{:#}", read(t).expect_err("must fail"));
        assert!(err("<mujoco><worldbody>").contains("never closed"));
        assert!(err("<mujoco><a></b></mujoco>").contains("closes"));
        assert!(err("<robot/>").contains("expected <mujoco>"));
        let h = HumanoidDesc::from_skeleton(&Skeleton::neutral());
        let text = write(&h);
        assert!(err(&text.replace("name=\"left_knee\"", "name=\"knee\"")).contains("\"knee\""));
        assert!(err(&text.replacen("mass=\"", "mass=\"x", 1)).contains("not a number"));
        assert!(err(&text.replace("torque_limit:head", "limit:head")).contains("torque limit"));
    }
}
