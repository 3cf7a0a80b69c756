//! The subtask's verdicts on candidates, owned in one part: retrieval asks and records
//! them, the waypoint stage reads a no before trying a target again, and the floors
//! carry them from floor to floor. A verdict is kept until what the reasoner reads of
//! its candidate changes, so nothing unchanged is asked twice in a subtask.

use std::collections::BTreeMap;

use ssmg_map::{ObjectId, ObjectInstance};
use ssmg_vlm::{CandidateView, ObjectEntry, VerdictInput};

/// Verification errors on one object before it is given up.
pub(super) const MAX_VERIFY_ERRORS: u32 = 3;

/// Views kept for a candidate while its second look waits: a prompt's worth.
const MAX_WAITED_VIEWS: usize = 8;

/// A verdict on a candidate, kept until what the reasoner reads of it changes.
#[derive(Debug, Clone, Copy)]
pub(super) struct Judgement {
    /// The candidate's views when judged (a stop's second verdict needs other views).
    views: u64,
    /// What the verdict was read from ([`read_digest`]).
    read: u64,
    errors: u32,
    /// The subtask's step when it was given.
    at_step: u32,
    /// How far the robot was from the candidate's centre then, metres (infinite for
    /// another floor's candidate).
    from_m: f64,
    /// Whether it was a yes (a failed question is none).
    yes: bool,
}

impl Judgement {
    /// The reasoner's answer on a candidate whose views and what the verdict was read
    /// from have the digests `[views, read]`, given at `at_step` from `from_m` away.
    pub(super) const fn answered(
        [views, read]: [u64; 2],
        at_step: u32,
        from_m: f64,
        yes: bool,
    ) -> Self {
        Self {
            views,
            read,
            errors: 0,
            at_step,
            from_m,
            yes,
        }
    }

    /// A question that failed, the `errors`-th in a row on this candidate.
    pub(super) const fn failed(errors: u32, at_step: u32) -> Self {
        Self {
            views: 0,
            read: 0,
            errors,
            at_step,
            from_m: f64::INFINITY,
            yes: false,
        }
    }

    /// A verdict of yes or no on no views, for tests of what follows from it.
    #[cfg(test)]
    pub(super) const fn for_tests(yes: bool) -> Self {
        Self::answered([0, 0], 0, f64::INFINITY, yes)
    }

    /// Whether the verdict was a no: a target given up before it must not be tried
    /// again on the strength of the yes that made it one.
    pub(super) const fn is_no(&self) -> bool {
        !self.yes && self.errors == 0
    }

    /// The digest of the candidate's views when it was judged.
    pub(super) const fn views_digest(&self) -> u64 {
        self.views
    }

    /// Failed questions in a row on this candidate.
    pub(super) const fn errors(&self) -> u32 {
        self.errors
    }

    /// The subtask's step when it was given.
    pub(super) const fn at_step(&self) -> u32 {
        self.at_step
    }

    /// How far the robot was from the candidate then, metres.
    pub(super) const fn distance_m(&self) -> f64 {
        self.from_m
    }

    /// Whether this verdict still answers for `o`, shown with `nearby` and judged
    /// from `input`: what it was read from is unchanged, or its questions failed too
    /// often.
    pub(super) fn settles(
        &self,
        o: &ObjectInstance,
        nearby: &[ObjectEntry],
        input: VerdictInput,
    ) -> bool {
        self.errors >= MAX_VERIFY_ERRORS || self.read == read_digest(o, nearby, input)
    }
}

/// A digest of what a verdict on `o` is read from: its views (or their captions
/// alone, for a reasoner that reads nothing else: a verdict on those cannot differ)
/// and the objects shown around it, `nearby`.
pub(super) fn read_digest(o: &ObjectInstance, nearby: &[ObjectEntry], input: VerdictInput) -> u64 {
    let own = match input {
        VerdictInput::Captions => o.captions_digest(),
        _ => o.views_digest(),
    };
    own ^ ObjectEntry::digest_of(nearby).rotate_left(29)
}

/// Whether `o`, shown with `nearby`, awaits a verdict read from `input`: none is on
/// record in `judged`, or the one there no longer answers for it.
fn awaits_verdict(
    judged: &BTreeMap<ObjectId, Judgement>,
    o: &ObjectInstance,
    nearby: &[ObjectEntry],
    input: VerdictInput,
) -> bool {
    judged
        .get(&o.id())
        .is_none_or(|j| !j.settles(o, nearby, input))
}

/// Adds to `views` those of `more` it does not hold yet, in their order.
pub(super) fn add_views(
    views: &mut Vec<CandidateView>,
    more: impl IntoIterator<Item = CandidateView>,
) {
    for v in more {
        if !views.contains(&v) {
            views.push(v);
        }
    }
}

/// The verdicts of one subtask: those on the robot's floor's candidates, those kept
/// for the other floors (their object ids are their memories'), the views each yes was
/// given on, and the views kept while a candidate's second look waits.
#[derive(Debug, Clone, Default)]
pub(super) struct Verdicts {
    /// The robot's floor's.
    here: BTreeMap<ObjectId, Judgement>,
    /// The other floors' the robot has been on or judged from afar, by floor.
    elsewhere: BTreeMap<usize, BTreeMap<ObjectId, Judgement>>,
    /// The views each candidate's verdict of yes was given on: a second verdict
    /// before a stop sees them with those kept since.
    yes_views: BTreeMap<ObjectId, Vec<CandidateView>>,
    /// The views each candidate of a floor held while its second look waited
    /// (`reverify_after_steps`), oldest first: the question at the end of the wait
    /// sees them with those it has then, so that a view it held and lost during the
    /// wait (a far one that showed its room, pushed out by closer ones) still counts.
    waited_views: BTreeMap<(usize, ObjectId), Vec<CandidateView>>,
}

impl Verdicts {
    /// The verdict on candidate `id` of the robot's floor.
    pub(super) fn get(&self, id: ObjectId) -> Option<&Judgement> {
        self.here.get(&id)
    }

    /// Whether candidate `id` of the robot's floor was judged not the target.
    pub(super) fn is_no(&self, id: ObjectId) -> bool {
        self.here.get(&id).is_some_and(Judgement::is_no)
    }

    /// Whether `o` of the robot's floor, shown with `nearby`, awaits a verdict read
    /// from `input` ([`awaits_verdict`]).
    pub(super) fn awaits(
        &self,
        o: &ObjectInstance,
        nearby: &[ObjectEntry],
        input: VerdictInput,
    ) -> bool {
        awaits_verdict(&self.here, o, nearby, input)
    }

    /// Whether `o` of `floor`'s memory, a floor the robot is not on, awaits a verdict
    /// ([`awaits_verdict`] on that floor's record; every candidate of a floor
    /// without one does).
    pub(super) fn awaits_on(
        &self,
        floor: usize,
        o: &ObjectInstance,
        nearby: &[ObjectEntry],
        input: VerdictInput,
    ) -> bool {
        self.elsewhere
            .get(&floor)
            .is_none_or(|judged| awaits_verdict(judged, o, nearby, input))
    }

    /// The verdicts kept for `floor`, a floor the robot is not on (the tests read the
    /// record; the stages ask [`Self::awaits_on`]).
    #[cfg(test)]
    pub(super) fn elsewhere(&self, floor: usize) -> Option<&BTreeMap<ObjectId, Judgement>> {
        self.elsewhere.get(&floor)
    }

    /// The record of `floor`'s verdicts, the robot being on `here`.
    pub(super) fn record(
        &mut self,
        floor: usize,
        here: usize,
    ) -> &mut BTreeMap<ObjectId, Judgement> {
        if floor == here {
            &mut self.here
        } else {
            self.elsewhere.entry(floor).or_default()
        }
    }

    /// Forgets the verdict on candidate `id` of the robot's floor: it is asked about
    /// again.
    pub(super) fn forget(&mut self, id: ObjectId) {
        self.here.remove(&id);
    }

    /// Keeps the views the yes on `id` was given on.
    pub(super) fn keep_yes_views(&mut self, id: ObjectId, views: Vec<CandidateView>) {
        self.yes_views.insert(id, views);
    }

    /// The views the yes on `id` was given on (none without one).
    pub(super) fn yes_views(&self, id: ObjectId) -> impl Iterator<Item = &CandidateView> {
        self.yes_views.get(&id).into_iter().flatten()
    }

    /// Keeps `views` of candidate `id` of `floor` while its second look waits, the
    /// newest [`MAX_WAITED_VIEWS`] of them.
    pub(super) fn keep_waiting(
        &mut self,
        floor: usize,
        id: ObjectId,
        views: impl IntoIterator<Item = CandidateView>,
    ) {
        let kept = self.waited_views.entry((floor, id)).or_default();
        add_views(kept, views);
        let over = kept.len().saturating_sub(MAX_WAITED_VIEWS);
        kept.drain(..over);
    }

    /// The views kept while candidate `id` of `floor` waited, taken: its wait is over.
    pub(super) fn take_waited(&mut self, floor: usize, id: ObjectId) -> Option<Vec<CandidateView>> {
        self.waited_views.remove(&(floor, id))
    }

    /// The verdicts as the robot arrives on floor `to` from `from`: each floor's stay
    /// with it (back there, nothing unchanged is asked again), `to`'s become the
    /// robot's floor's. The views kept for a yes or a wait are not carried: the
    /// subtask goes on from retrieval on the new floor.
    pub(super) fn moved(mut self, from: usize, to: usize) -> Self {
        self.elsewhere.insert(from, self.here);
        let here = self.elsewhere.remove(&to).unwrap_or_default();
        Self {
            here,
            elsewhere: self.elsewhere,
            yes_views: BTreeMap::new(),
            waited_views: BTreeMap::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    fn view(caption: &str) -> CandidateView {
        CandidateView {
            caption: caption.into(),
            image_png: None,
            score: 0.5,
        }
    }

    #[test]
    fn a_verdict_kept_on_one_floor_is_not_read_on_another() {
        let id = ObjectId(3);
        let mut v = Verdicts::default();
        v.record(0, 0).insert(id, Judgement::for_tests(false));
        assert!(v.is_no(id));
        let v = v.moved(0, 1);
        assert!(v.get(id).is_none(), "floor 0's verdict read on floor 1");
        assert!(!v.is_no(id));
        assert!(
            v.elsewhere(0)
                .is_some_and(|r| r.get(&id).is_some_and(Judgement::is_no))
        );
        let v = v.moved(1, 0);
        assert!(v.is_no(id), "floor 0's verdict lost on coming back");
        assert!(v.elsewhere(0).is_none_or(BTreeMap::is_empty));
    }

    #[test]
    fn a_candidate_elsewhere_awaits_a_verdict_until_its_own_floor_keeps_one() {
        use ssmg_map::{ObjectMap, ObjectMapConfig, ObjectView};
        let mut map = ObjectMap::new(ObjectMapConfig::default()).unwrap();
        let points: Vec<glam::Vec3> = (0..64)
            .map(|k| glam::Vec3::new((k % 4) as f32 * 0.05, (k / 4 % 4) as f32 * 0.05, 0.5))
            .collect();
        let view = ObjectView {
            world_from_camera: nalgebra::Isometry3::identity(),
            caption: String::new(),
            score: 0.5,
            image_png: None,
        };
        map.fuse_points("lamp", &points, view).unwrap();
        let o = map.iter().next().unwrap();
        let input = VerdictInput::Views;
        let mut v = Verdicts::default();
        assert!(v.awaits_on(2, o, &[], input), "no record on floor 2 yet");
        // A candidate given up after its errors is settled, whatever it shows.
        v.record(2, 0)
            .insert(o.id(), Judgement::failed(MAX_VERIFY_ERRORS, 7));
        assert!(!v.awaits_on(2, o, &[], input));
        assert!(
            v.awaits_on(3, o, &[], input),
            "floor 2's record read on floor 3"
        );
        assert!(
            v.awaits(o, &[], input),
            "floor 2's record read on the robot's"
        );
    }

    #[test]
    fn a_verdict_for_another_floor_goes_to_its_record() {
        let id = ObjectId(1);
        let mut v = Verdicts::default();
        v.record(2, 0).insert(id, Judgement::for_tests(true));
        assert!(v.get(id).is_none());
        assert_eq!(v.elsewhere(2).map(BTreeMap::len), Some(1));
        let v = v.moved(0, 2);
        assert!(v.get(id).is_some_and(|j| !j.is_no()));
    }

    #[test]
    fn the_views_of_a_yes_and_of_a_wait_stay_on_their_floor() {
        let id = ObjectId(1);
        let mut v = Verdicts::default();
        v.keep_yes_views(id, vec![view("a")]);
        v.keep_waiting(0, id, [view("b")]);
        assert_eq!(v.yes_views(id).count(), 1);
        let mut v = v.moved(0, 1);
        assert_eq!(v.yes_views(id).count(), 0);
        assert!(v.take_waited(0, id).is_none());
    }

    #[test]
    fn a_failed_question_is_no_verdict_of_no() {
        let j = Judgement::failed(1, 4);
        assert!(!j.is_no());
        assert_eq!(j.errors(), 1);
        assert_eq!(j.at_step(), 4);
        assert!(j.distance_m().is_infinite());
    }

    proptest! {
        #[test]
        fn a_wait_keeps_at_most_a_prompt_of_views_the_newest_and_each_once(
            captions in prop::collection::vec(0u8..20, 0..40),
        ) {
            let id = ObjectId(7);
            let mut v = Verdicts::default();
            for c in &captions {
                v.keep_waiting(1, id, [view(&c.to_string())]);
            }
            let kept = v.take_waited(1, id).unwrap_or_default();
            prop_assert!(kept.len() <= MAX_WAITED_VIEWS);
            let got: Vec<String> = kept.iter().map(|k| k.caption.clone()).collect();
            for (i, c) in got.iter().enumerate() {
                prop_assert!(!got[..i].contains(c), "{c} kept twice");
                prop_assert!(captions.iter().any(|x| x.to_string() == *c));
            }
            if let Some(last) = captions.last() {
                prop_assert!(got.contains(&last.to_string()), "the newest view dropped");
            }
            prop_assert!(v.take_waited(1, id).is_none());
        }

        #[test]
        fn moving_floors_and_back_keeps_every_record(
            ids in prop::collection::vec(0u32..50, 0..20),
            floors in prop::collection::vec(0usize..4, 1..6),
        ) {
            let mut v = Verdicts::default();
            for id in &ids {
                v.record(0, 0).insert(ObjectId(*id), Judgement::for_tests(id % 2 == 0));
            }
            let mut here = 0;
            for f in floors {
                if f != here {
                    v = v.moved(here, f);
                    here = f;
                }
            }
            if here != 0 {
                v = v.moved(here, 0);
            }
            for id in &ids {
                prop_assert_eq!(v.is_no(ObjectId(*id)), id % 2 == 1);
            }
        }
    }
}
