//! `hoi-gpu skeleton`: inspect the body model.

use hoi_gpu::motion::skeleton::{BodyShape, Skeleton, JOINT_NAMES, NUM_JOINTS, PARENTS};

#[derive(clap::Args)]
pub struct SkeletonArgs {
    /// Standing height (m).
    #[arg(long, default_value_t = 1.70)]
    height: f32,
    /// Print JSON instead of a markdown table.
    #[arg(long)]
    json: bool,
}

pub fn skeleton(a: SkeletonArgs) -> anyhow::Result<()> {
    anyhow::ensure!((1.0..=2.5).contains(&a.height), "--height {} m is outside 1.0..2.5 m", a.height);
    let s = Skeleton::from_shape(BodyShape { height_m: a.height, ..BodyShape::default() });
    let rest = s.rest_positions();
    let pelvis_z = s.pelvis_rest_height();
    if a.json {
        let joints: Vec<_> = (0..NUM_JOINTS)
            .map(|j| serde_json::json!({
                "index": j, "name": JOINT_NAMES[j], "parent": PARENTS[j],
                "offset_m": s.offsets[j].to_array(),
                "rest_height_m": pelvis_z + rest[j].z,
            }))
            .collect();
        println!("{}", serde_json::json!({"height_m": a.height, "pelvis_rest_height_m": pelvis_z, "joints": joints}));
        return Ok(());
    }
    println!("| idx | joint | parent | offset x, y, z (m) | rest height (m) |");
    println!("|---|---|---|---|---|");
    for j in 0..NUM_JOINTS {
        let o = s.offsets[j];
        let parent = PARENTS[j].map_or("-".to_string(), |p| JOINT_NAMES[p].to_string());
        println!("| {j} | {} | {parent} | {:.3}, {:.3}, {:.3} | {:.3} |", JOINT_NAMES[j], o.x, o.y, o.z, pelvis_z + rest[j].z);
    }
    Ok(())
}
