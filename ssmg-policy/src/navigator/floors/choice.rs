//! The choice of the next floor: the floors not searched out, the likeliest by the
//! floor question's beliefs (the model asked which floor the target is on, shown each
//! floor's objects), the nearest on a tie, and the floors out of reach tried once more.

use std::collections::BTreeMap;

use ssmg_graph::Memory;
use ssmg_vlm::{FloorContext, ObjectEntry};

use super::{Building, FloorSearch, Floors, Leaving};
use crate::config::FloorOrder;
use crate::navigator::ask::answer_cost_a_question;
use crate::navigator::view::View;
use crate::navigator::{NavGoal, Navigator};

// Floor beliefs this close to the best count as a tie, broken by distance.
const BELIEF_TIE: f64 = 1.0;

// What the floor digest shows per category: a few captions, from different objects.
const CAPTIONS_PER_CATEGORY: usize = 5;

/// A floor's objects for the floor question: one entry per category (the id of its
/// first object), with captions of up to [`CAPTIONS_PER_CATEGORY`] of its objects.
fn floor_digest(memory: &Memory) -> Vec<ObjectEntry> {
    let mut by_class: BTreeMap<&str, ObjectEntry> = BTreeMap::new();
    for o in memory.objects().iter() {
        let entry = by_class.entry(o.category()).or_insert_with(|| ObjectEntry {
            id: u64::from(o.id().0),
            class: o.category().to_owned(),
            captions: Vec::new(),
        });
        if entry.captions.len() < CAPTIONS_PER_CATEGORY
            && let Some(view) = o.best_view().filter(|v| !v.caption.is_empty())
        {
            entry.captions.push(view.caption.clone());
        }
    }
    by_class.into_values().collect()
}

impl Building<'_> {
    /// The floor to search next, other than this one and those searched out, and the
    /// way there.
    pub(in crate::navigator) fn next_floor(&self) -> Option<Leaving> {
        if self.floors.links.is_empty() {
            return None;
        }
        let here = self.view.floor;
        let left: Vec<usize> = (0..self.floors.graph.floors())
            .filter(|f| *f != here && !self.search.is_done(*f))
            .collect();
        match self.view.config.floor_order {
            FloorOrder::ByIndex => left.into_iter().find_map(|f| self.leave_for(f)),
            FloorOrder::FloorGraph => self.likeliest_of(left),
        }
    }

    /// Of `floors`, the likeliest by the last floor answer that a link leads to; among
    /// floors within [`BELIEF_TIE`] of it (all of them, without an answer), the
    /// nearest. The way there.
    pub(super) fn likeliest_of(&self, floors: Vec<usize>) -> Option<Leaving> {
        let routes: Vec<(usize, f64, usize)> = floors
            .into_iter()
            .filter_map(|f| self.route_to_floor(f).map(|(d, link)| (f, d, link)))
            .collect();
        let belief = |f: usize| {
            self.search
                .floor_beliefs
                .as_ref()
                .and_then(|b| b.get(f).copied())
                .unwrap_or(0.0)
        };
        let best = routes
            .iter()
            .map(|r| belief(r.0))
            .fold(f64::NEG_INFINITY, f64::max);
        routes
            .iter()
            .filter(|r| belief(r.0) >= best - BELIEF_TIE)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|&(to, _, link)| Leaving::toward(to, link))
    }
}

impl Navigator {
    /// This floor has no frontier left to reach: it is marked explored, and, with
    /// [`FloorOrder::FloorGraph`], the floor to explore before revisiting any (one not
    /// searched out in this subtask whose memory has seen nothing or has frontiers,
    /// and was not explored to its end), chosen as [`Building::next_floor`] chooses.
    pub(in crate::navigator) fn unexplored_floor(&mut self) -> Option<Leaving> {
        let here = self.floors.floor;
        self.explored.insert(here);
        if self.config.floor_order != FloorOrder::FloorGraph || self.floors.links.is_empty() {
            return None;
        }
        let min_cells = self.config.frontier_min_cells;
        let left: Vec<usize> = (0..self.floors.graph.floors())
            .filter(|f| {
                *f != here
                    && !self.sub.search.is_done(*f)
                    && !self.explored.contains(f)
                    && self.floors.others.get(f).is_none_or(|m| {
                        // A memory that has seen nothing has no frontier either: the
                        // one put aside when the first observation names another
                        // floor than the navigator was built for.
                        m.occupancy().observed_rect().is_none()
                            || !ssmg_map::frontiers(m.occupancy(), min_cells).is_empty()
                    })
            })
            .collect();
        self.building().likeliest_of(left)
    }

    /// The floor question, when it is due: the reasoner's belief that the target is
    /// on each floor, from each floor's digest. When another floor neither searched
    /// out nor explored to its end is likelier than this one by
    /// [`crate::NavigatorConfig::floor_leave_margin`] and a link leads there, the way
    /// there and the two beliefs. An explored floor is left to the visit order across
    /// floors (and its pending candidates to [`Retrieval::floor_with_match`](crate::navigator::retrieval::Retrieval)): sent there
    /// by its belief, the robot would find nothing to explore and leave again.
    pub(in crate::navigator) fn floor_question(
        &mut self,
        goal: &NavGoal,
    ) -> Option<(Leaving, f64, f64)> {
        let every = self.config.floor_question_steps?;
        if self.floors.links.is_empty()
            || self.config.floor_order != FloorOrder::FloorGraph
            || self.sub.steps < self.sub.search.floor_asked_at.saturating_add(every)
        {
            return None;
        }
        self.sub.search.floor_asked_at = self.sub.steps;
        if !self.may_ask() {
            return None;
        }
        let contexts = self.floor_contexts();
        let answer = self.models.reasoner.floor_beliefs(&goal.goal, &contexts);
        let cost = answer_cost_a_question(&answer, |b| b.source);
        self.sub.asked.beliefs += u32::from(cost);
        let beliefs: Vec<f64> = match answer {
            Ok(b) if b.len() == contexts.len() => b.iter().map(|b| b.value).collect(),
            Ok(_) | Err(_) => return None,
        };
        let here = self.floors.floor;
        let own = beliefs.get(here).copied()?;
        self.sub.search.floor_beliefs = Some(beliefs.clone());
        let (to, there) = beliefs
            .iter()
            .enumerate()
            .filter(|(f, _)| {
                *f != here && !self.sub.search.is_done(*f) && !self.explored.contains(f)
            })
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|(f, b)| (f, *b))?;
        if there - own < self.config.floor_leave_margin {
            return None;
        }
        let leaving = self.building().leave_for(to)?;
        Some((leaving, own, there))
    }

    /// What the floor question shows of every floor: objects seen (one entry per
    /// category, with a few of its captions), area seen, frontiers left, whether it
    /// is searched out.
    pub(super) fn floor_contexts(&self) -> Vec<FloorContext> {
        (0..self.floors.graph.floors())
            .map(|f| {
                let memory = self.floor_memory(f);
                let explored_m2 = memory.map_or(0, |m| {
                    let occ = m.occupancy();
                    let cells = occ.observed_data().iter().filter(|&&o| o).count();
                    (cells as f64 * occ.spec().resolution_m().powi(2)).round() as u32
                });
                let searched = self.sub.search.is_done(f);
                let frontiers = match memory {
                    _ if searched => 0,
                    Some(_) if f == self.floors.floor => {
                        self.view().frontier_points(&self.sub.targets).len()
                    }
                    Some(m) => {
                        ssmg_map::frontiers(m.occupancy(), self.config.frontier_min_cells).len()
                    }
                    None => 0,
                };
                FloorContext {
                    floor: f as u64,
                    here: f == self.floors.floor,
                    explored_m2,
                    frontiers: u32::try_from(frontiers).unwrap_or(u32::MAX),
                    searched,
                    objects: memory.map_or_else(Vec::new, floor_digest),
                }
            })
            .collect()
    }

    /// With no floor left to search: the floors given up for want of a way there at
    /// an earlier step are searchable again, their links too (the map has grown
    /// since, and keep-outs after bumps may have lapsed), and the next of them, as
    /// [`Building::next_floor`] chooses. Each is tried again once in a subtask, and not
    /// at the step it was given up, so a way that is still missing ends the search.
    /// Links the base refused stay given up.
    pub(in crate::navigator) fn next_floor_again(&mut self) -> Option<Leaving> {
        let (view, s) = self.split();
        next_floor_again(view, s.floors, s.search)
    }
}
/// The floors given up as out of reach that are due again (see
/// [`Navigator::next_floor_again`]) reopened, their links taken back but for those
/// refused, and the next floor among them as [`Building::next_floor`] chooses.
pub(in crate::navigator) fn next_floor_again(
    view: View,
    floors: &Floors,
    search: &mut FloorSearch,
) -> Option<Leaving> {
    let again = search.due_again(view.step);
    if again.is_empty() {
        return None;
    }
    for floor in again {
        search.reopen(floor);
        let (links, refused) = (&floors.links, &search.links_refused);
        search.links_given_up.retain(|&l| {
            refused.contains(&l) || links.get(l).is_none_or(|l| l.link.end_on(floor).is_none())
        });
        // Only refused links lead there: it stays given up.
        let building = Building {
            view,
            floors,
            search,
        };
        if building.route_to_floor(floor).is_none() {
            search.mark_done(floor);
        }
    }
    Building {
        view,
        floors,
        search,
    }
    .next_floor()
}
