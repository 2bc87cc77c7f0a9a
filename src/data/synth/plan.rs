//! What each sequence of a dataset shows: the interaction kinds, which objects go with which
//! kind, and the deterministic assignment of (object, kind) and subject to a sequence index so
//! that the default dataset contains every pair for every subject.

use super::grasp::GraspStyle;
use super::subjects::NUM_SUBJECTS;

/// Interaction kinds of DATA.md ("push/pull" is two kinds: walking forwards or backwards).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Kind {
    /// Two hands on the sides: lift, carry along a path, put down.
    LiftCarry,
    /// One (right) hand: pick up, carry, put down.
    OneHandCarry,
    /// Two hands on the near face, walk forwards, the object slides on the floor.
    Push,
    /// Two hands on the near face, walk backwards, the object slides on the floor.
    Pull,
    /// Two hands on the sides, step around the object so it turns about its vertical axis.
    Rotate,
}

pub const KINDS: [Kind; 5] = [Kind::LiftCarry, Kind::OneHandCarry, Kind::Push, Kind::Pull, Kind::Rotate];

impl Kind {
    /// Name stored in `SequenceMeta::kind`.
    pub fn name(self) -> &'static str {
        match self {
            Kind::LiftCarry => "lift_carry",
            Kind::OneHandCarry => "one_hand_carry",
            Kind::Push => "push",
            Kind::Pull => "pull",
            Kind::Rotate => "rotate",
        }
    }

    /// Whether the object leaves the floor.
    pub fn lifts(self) -> bool {
        matches!(self, Kind::LiftCarry | Kind::OneHandCarry)
    }

    /// How the hands hold the object for this kind.
    pub fn grasp_style(self) -> GraspStyle {
        match self {
            Kind::LiftCarry | Kind::Rotate => GraspStyle::Sides,
            Kind::Push | Kind::Pull => GraspStyle::Front,
            Kind::OneHandCarry => GraspStyle::OneHand,
        }
    }
}

/// Every (object, kind) pair the generator produces (DATA.md's grouping of the 15 objects).
pub const COMBOS: [(&str, Kind); 24] = [
    ("largebox", Kind::LiftCarry), ("smallbox", Kind::LiftCarry), ("plasticbox", Kind::LiftCarry),
    ("trashcan", Kind::LiftCarry), ("monitor", Kind::LiftCarry), ("smalltable", Kind::LiftCarry),
    ("woodchair", Kind::LiftCarry), ("whitechair", Kind::LiftCarry),
    ("suitcase", Kind::OneHandCarry), ("floorlamp", Kind::OneHandCarry), ("mop", Kind::OneHandCarry),
    ("vacuum", Kind::OneHandCarry), ("tripod", Kind::OneHandCarry), ("clothesstand", Kind::OneHandCarry),
    ("largetable", Kind::Push), ("woodchair", Kind::Push), ("whitechair", Kind::Push),
    ("largetable", Kind::Pull), ("woodchair", Kind::Pull), ("whitechair", Kind::Pull),
    ("largebox", Kind::Rotate), ("plasticbox", Kind::Rotate), ("trashcan", Kind::Rotate), ("largetable", Kind::Rotate),
];

/// Sequences in the default dataset: every (object, kind) pair once per subject.
pub const DEFAULT_SEQUENCES: usize = COMBOS.len() * NUM_SUBJECTS as usize;

/// The content of sequence `index`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SequencePlan {
    pub index: usize,
    pub subject: u32,
    pub object: &'static str,
    pub kind: Kind,
}

/// Pair `index % 24`, subject shifted by one every full round of pairs: since 25 and 17 are
/// coprime, any 17 consecutive rounds give every pair to every subject.
pub fn plan(index: usize) -> SequencePlan {
    let (object, kind) = COMBOS[index % COMBOS.len()];
    let subject = ((index + index / COMBOS.len()) % NUM_SUBJECTS as usize) as u32 + 1;
    SequencePlan { index, subject, object, kind }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    #[test]
    fn default_plan_covers_every_pair_for_every_subject() {
        let pairs: HashSet<(u32, &str, Kind)> = (0..DEFAULT_SEQUENCES).map(plan).map(|p| (p.subject, p.object, p.kind)).collect();
        assert_eq!(pairs.len(), DEFAULT_SEQUENCES);
        let test_objects: HashSet<&str> = (0..DEFAULT_SEQUENCES).map(plan).filter(|p| p.subject > 15).map(|p| p.object).collect();
        assert_eq!(test_objects.len(), 15, "every object in the test split");
        let kinds: HashSet<Kind> = COMBOS.iter().map(|c| c.1).collect();
        assert_eq!(kinds.len(), KINDS.len());
    }
}
