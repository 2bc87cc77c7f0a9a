//! Text prompts from templates that name the action, the object and where it goes.

use super::plan::Kind;
use crate::rng::Rng;

/// Readable object name ("smallbox" -> "small box").
pub fn object_phrase(object: &str) -> &str {
    match object {
        "largebox" => "large box",
        "smallbox" => "small box",
        "plasticbox" => "plastic box",
        "trashcan" => "trash can",
        "largetable" => "large table",
        "smalltable" => "small table",
        "woodchair" => "wooden chair",
        "whitechair" => "white chair",
        "floorlamp" => "floor lamp",
        "clothesstand" => "clothes stand",
        other => other,
    }
}

/// Where the object goes, from the transport direction relative to the subject's heading at the
/// grasp (rad, counter-clockwise positive): "forward", "to the left", "to the right".
pub fn direction_phrase(relative_rad: f32) -> &'static str {
    if relative_rad.abs() < 0.5 {
        "forward"
    } else if relative_rad > 0.0 {
        "to the left"
    } else {
        "to the right"
    }
}

/// A prompt for `kind` on `object`; `relative_rad` is the transport direction (or, for
/// `Rotate`, the turn angle).
pub fn prompt(kind: Kind, object: &str, relative_rad: f32, rng: &mut Rng) -> String {
    let o = object_phrase(object);
    let d = direction_phrase(relative_rad);
    let turn = if relative_rad > 0.0 { "to the left" } else { "to the right" };
    let options: [String; 3] = match kind {
        Kind::LiftCarry => [
            format!("Lift the {o}, carry it {d} and put it down."),
            format!("Pick up the {o} with both hands, walk {d} with it and set it down."),
            format!("Carry the {o} {d}, then put it back on the floor."),
        ],
        Kind::OneHandCarry => [
            format!("Pick up the {o} with the right hand, carry it {d} and put it down."),
            format!("Grab the {o} with one hand and move it {d}."),
            format!("Carry the {o} {d} in the right hand and set it down."),
        ],
        Kind::Push => [
            format!("Push the {o} {d} along the floor."),
            format!("Walk up to the {o} and push it {d}."),
            format!("Slide the {o} {d} by pushing it."),
        ],
        Kind::Pull => [
            format!("Pull the {o} backwards along the floor."),
            format!("Drag the {o} towards you, walking backwards."),
            format!("Grab the {o} and pull it back across the floor."),
        ],
        Kind::Rotate => [
            format!("Turn the {o} {turn} in place."),
            format!("Rotate the {o} {turn} without moving it away."),
            format!("Hold the {o} and turn it {turn} on the spot."),
        ],
    };
    options[rng.below(options.len())].clone()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prompts_name_action_object_and_direction() {
        let mut rng = Rng::for_sequence(1, 2);
        let p = prompt(Kind::LiftCarry, "smallbox", 1.2, &mut rng);
        assert!(p.contains("small box") && p.contains("to the left"), "{p}");
        let p = prompt(Kind::Push, "largetable", -0.1, &mut rng);
        assert!(p.contains("large table") && p.contains("forward"), "{p}");
        let p = prompt(Kind::Rotate, "trashcan", -1.0, &mut rng);
        assert!(p.contains("trash can") && p.contains("to the right"), "{p}");
    }
}
