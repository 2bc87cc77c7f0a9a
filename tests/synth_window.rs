//! The generation test window (frames 0-119, METRICS.md "Test protocol") shows the interaction:
//! sequences start near the object, so it is grasped and moved inside the window.

use hoi_gpu::data::synth::plan::{plan, Kind, COMBOS};
use hoi_gpu::data::synth::{generate_sequence, ObjectLibrary};
use hoi_gpu::motion::features::{Frame, FRAME_DIM};

/// Length of the evaluated window (frames).
const WINDOW: usize = 120;

fn holding(f: &Frame) -> bool {
    f.contact[0] > 0.5 || f.contact[1] > 0.5
}

/// Largest translation (m) and rotation (rad) of the object from its frame-0 pose within the window,
/// and the fraction of window frames with a hand contact label.
fn window_motion(frames: &[Frame]) -> (f32, f32, f32) {
    let f = &frames[..WINDOW.min(frames.len())];
    let first = &f[0];
    let moved = f.iter().map(|x| x.obj_pos.distance(first.obj_pos)).fold(0.0, f32::max);
    let turned = f
        .iter()
        .map(|x| {
            let r = x.obj_rot * first.obj_rot.transpose();
            ((r.x_axis.x + r.y_axis.y + r.z_axis.z - 1.0) * 0.5).clamp(-1.0, 1.0).acos()
        })
        .fold(0.0, f32::max);
    let contact = f.iter().filter(|x| holding(x)).count() as f32 / f.len() as f32;
    (moved, turned, contact)
}

#[test]
fn the_object_is_grasped_and_moved_inside_the_first_window() {
    let lib = ObjectLibrary::build().expect("library");
    let mut moving = 0;
    let mut contact_sum = 0.0;
    for index in 0..COMBOS.len() {
        let s = generate_sequence(&lib, 5, index).expect("sequence");
        let p = plan(index);
        let frames: Vec<Frame> = s.frames.chunks_exact(FRAME_DIM).map(|v| Frame::from_vector(v).expect("frame")).collect();
        let (moved, turned, contact) = window_motion(&frames);
        let first_contact = frames.iter().position(holding);
        println!("{index:2} {:>13} {:>14} moved {moved:.3} m turned {:.1} deg contact {contact:.2} first {first_contact:?}", p.object, p.kind.name(), turned.to_degrees());
        let moves = if p.kind == Kind::Rotate { turned > 15f32.to_radians() } else { moved > 0.1 };
        moving += usize::from(moves);
        contact_sum += contact;
    }
    let n = COMBOS.len() as f32;
    assert!(moving as f32 >= 0.9 * n, "the object moves inside the window in {moving} of {n} sequences");
    assert!(contact_sum / n >= 0.25, "hand contact covers {:.3} of the window on average", contact_sum / n);
}
