//! The objects as the generator uses them: for every (object, kind) pair of the plan, the catalogue
//! mesh turned so its grip is approached from -x, and the grasp; plus each object's OBJ text.

use super::grasp::{alignment, choose_grip, grasp_from_grip, Grasp};
use super::object::ObjectModel;
use super::plan::{Kind, COMBOS};
use crate::geometry::objects::object;
use anyhow::{Context, Result};
use glam::Quat;
use std::collections::BTreeMap;

/// One prepared (object, kind) pair.
pub struct Prepared {
    pub model: ObjectModel,
    pub grasp: Grasp,
}

/// Everything the generator needs about objects; built once, shared by all threads.
pub struct ObjectLibrary {
    prepared: BTreeMap<(String, Kind), Prepared>,
    /// Rest-pose models (align identity) for measuring stored frames.
    rest: BTreeMap<&'static str, ObjectModel>,
    /// OBJ text of every object, for `objects/NAME.obj`.
    obj_text: BTreeMap<&'static str, String>,
}

impl ObjectLibrary {
    /// Prepares every pair of [`COMBOS`] from the catalogue.
    pub fn build() -> Result<ObjectLibrary> {
        let mut lib = ObjectLibrary { prepared: BTreeMap::new(), rest: BTreeMap::new(), obj_text: BTreeMap::new() };
        for &(name, kind) in COMBOS.iter() {
            let obj = object(name)?;
            let (grip, style) = choose_grip(&obj, kind.grasp_style())?;
            let model = ObjectModel::new(name, &obj.mesh.vertices, &obj.mesh.triangles, alignment(&grip))?;
            let grasp = grasp_from_grip(&model, &grip, style, obj.grasp.height_range_m)
                .with_context(|| format!("preparing `{name}` for {}", kind.name()))?;
            lib.prepared.insert((name.to_string(), kind), Prepared { model, grasp });
            if !lib.rest.contains_key(name) {
                lib.rest.insert(name, ObjectModel::new(name, &obj.mesh.vertices, &obj.mesh.triangles, Quat::IDENTITY)?);
                lib.obj_text.insert(name, obj.mesh.to_obj_string());
            }
        }
        Ok(lib)
    }

    pub fn prepared(&self, object: &str, kind: Kind) -> Result<&Prepared> {
        self.prepared.get(&(object.to_string(), kind)).with_context(|| format!("the generator has no `{}` interaction with `{object}`", kind.name()))
    }

    /// The rest-pose model of an object.
    pub fn rest_model(&self, object: &str) -> Result<&ObjectModel> {
        self.rest.get(object).with_context(|| format!("object `{object}` is not used by the generator"))
    }

    /// (name, OBJ text) of the objects whose names are in `used`.
    pub fn obj_files<'a>(&self, used: impl IntoIterator<Item = &'a str>) -> Vec<(String, String)> {
        let used: std::collections::BTreeSet<&str> = used.into_iter().collect();
        self.obj_text.iter().filter(|(n, _)| used.contains(*n)).map(|(n, t)| (n.to_string(), t.clone())).collect()
    }
}
