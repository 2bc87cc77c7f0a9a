//! Cost of the task terms per environment and policy step (default config): observation,
//! reward, termination, normalisation. Run: `cargo bench --bench sim_terms`.

use criterion::{criterion_group, criterion_main, Criterion};
use glam::{Quat, Vec3};
use hoi_gpu::motion::kinematics::{BodyState, SimState};
use hoi_gpu::motion::skeleton::{BodyShape, Skeleton, NUM_JOINTS};
use hoi_gpu::sim::config::TaskConfig;
use hoi_gpu::sim::obs::{write_obs, Contacts, ObsInput, ObsLayout, RunningNorm};
use hoi_gpu::sim::reward::reward;
use hoi_gpu::sim::termination::{box_corners, Mode, TerminationState};
use std::hint::black_box;

/// A rest-pose body turned by `yaw`, with an object in front; `yaw` varies the frames.
fn state(yaw: f32) -> SimState {
    let rest = Skeleton::neutral().rest_positions();
    let q = Quat::from_rotation_z(yaw);
    let root = Vec3::new(0.0, 0.0, 0.95);
    let bodies: [BodyState; NUM_JOINTS] = std::array::from_fn(|j| BodyState {
        pos: root + q * rest[j],
        rot: q,
        lin_vel: Vec3::new(0.5, 0.0, 0.0),
        ang_vel: Vec3::new(0.0, 0.0, 0.3),
    });
    let object = BodyState { pos: root + q * Vec3::new(0.5, 0.0, 0.0), rot: q, lin_vel: Vec3::ZERO, ang_vel: Vec3::ZERO };
    SimState { bodies, object, contact: [1.0, 1.0, 1.0, 1.0] }
}

fn terms(c: &mut Criterion) {
    let cfg = TaskConfig::default();
    let layout = ObsLayout::new(&cfg);
    let reference: Vec<SimState> = (0..20).map(|t| state(0.01 * t as f32)).collect();
    let sim = state(0.05);
    let contacts = Contacts::NONE;
    let code = vec![0.1; cfg.obs.geometry_code_dim];
    let shape = BodyShape::default();
    let corners = box_corners(Vec3::splat(-0.2), Vec3::splat(0.2));
    let mut out = vec![0.0; layout.dim];
    let input = ObsInput { sim: &sim, contacts: &contacts, reference: &reference, next: 1, body_shape: &shape, geometry_code: &code };
    c.bench_function("write_obs", |b| b.iter(|| write_obs(&cfg, &layout, black_box(&input), &mut out).expect("valid input")));
    c.bench_function("reward", |b| b.iter(|| reward(&cfg, black_box(&sim), &contacts, &reference[1])));
    let mut state = TerminationState::new();
    c.bench_function("termination", |b| b.iter(|| state.check(&cfg, Mode::Training, black_box(&sim), &contacts, &reference[1], &corners)));
    let mut norm = RunningNorm::new(layout.dim, cfg.obs.clip);
    norm.update(&out).expect("one row");
    c.bench_function("normalize", |b| b.iter(|| norm.normalize(black_box(&mut out)).expect("one row")));
}

criterion_group!(benches, terms);
criterion_main!(benches);
