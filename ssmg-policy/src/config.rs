//! Navigator parameters and the method variants of the paper's ablation.

use serde::{Deserialize, Serialize};
use ssmg_graph::{MemoryConfig, PictureConfig};
use ssmg_plan::Budget;

use crate::PolicyError;

/// What the robot remembers.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MapVariant {
    /// Object semantics only (object map and occupancy kept between subtasks), no
    /// skeleton nodes: retrieval works, revisiting does not.
    SemanticMap,
    /// The value map of the current goal only: every new goal starts from empty maps,
    /// as VLFM does. No reusable memory.
    ValueMap,
    /// The Semantic Skeleton Memory Graph: everything.
    Ssmg,
}

/// How the next target is chosen.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlannerVariant {
    /// The single best target: the highest-value frontier (nearest on ties), the
    /// highest-belief junction.
    Greedy,
    /// The long-horizon planner over frontiers, no revisiting stage.
    LhpNoRevisit,
    /// The long-horizon planner over frontiers and over junctions when revisiting.
    Lhp,
}

/// A method variant: a map and a planner. In a file, one of the names of
/// [`Variant::NAMED`] (`ssmg-lhp`), or `{map, planner}` for the combinations without one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Variant {
    /// The memory.
    pub map: MapVariant,
    /// The planner.
    pub planner: PlannerVariant,
}

impl Variant {
    /// The paper's full method: SSMG with the long-horizon planner.
    pub const FULL: Self = Self {
        map: MapVariant::Ssmg,
        planner: PlannerVariant::Lhp,
    };

    /// The five variants of the ablation, by their command-line names.
    pub const NAMED: [(&'static str, Self); 5] = [
        ("ssmg-lhp", Self::FULL),
        (
            "ssmg-lhp-norevisit",
            Self {
                map: MapVariant::Ssmg,
                planner: PlannerVariant::LhpNoRevisit,
            },
        ),
        (
            "ssmg-greedy",
            Self {
                map: MapVariant::Ssmg,
                planner: PlannerVariant::Greedy,
            },
        ),
        (
            "value-greedy",
            Self {
                map: MapVariant::ValueMap,
                planner: PlannerVariant::Greedy,
            },
        ),
        (
            "semantic-greedy",
            Self {
                map: MapVariant::SemanticMap,
                planner: PlannerVariant::Greedy,
            },
        ),
    ];

    /// A variant by name (`ssmg-lhp`, `ssmg-lhp-norevisit`, `ssmg-greedy`,
    /// `value-greedy`, `semantic-greedy`).
    pub fn by_name(name: &str) -> Option<Self> {
        Self::NAMED
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, v)| *v)
    }

    /// The variant's name, if it is one of [`Self::NAMED`].
    pub fn name(&self) -> Option<&'static str> {
        Self::NAMED.iter().find(|(_, v)| v == self).map(|(n, _)| *n)
    }

    /// Whether memory survives a new goal.
    pub const fn keeps_memory(&self) -> bool {
        !matches!(self.map, MapVariant::ValueMap)
    }

    /// Whether the skeleton and the memory graph are built.
    pub const fn uses_graph(&self) -> bool {
        matches!(self.map, MapVariant::Ssmg)
    }

    /// Whether the revisiting stage runs when exploration is done.
    pub const fn revisits(&self) -> bool {
        self.uses_graph() && !matches!(self.planner, PlannerVariant::LhpNoRevisit)
    }

    /// Whether visit orders come from the long-horizon planner.
    pub const fn long_horizon(&self) -> bool {
        !matches!(self.planner, PlannerVariant::Greedy)
    }
}

/// [`Variant`] in a file: its name, or its parts.
#[derive(Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(untagged)]
enum VariantForm {
    /// One of [`Variant::NAMED`].
    Named(String),
    /// A map and a planner.
    Parts {
        /// The memory.
        map: MapVariant,
        /// The planner.
        planner: PlannerVariant,
    },
}

impl Serialize for Variant {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self.name() {
            Some(n) => VariantForm::Named(n.to_owned()),
            None => VariantForm::Parts {
                map: self.map,
                planner: self.planner,
            },
        }
        .serialize(s)
    }
}

impl<'de> Deserialize<'de> for Variant {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        match VariantForm::deserialize(d)? {
            VariantForm::Named(n) => Self::by_name(&n).ok_or_else(|| {
                let names: Vec<&str> = Self::NAMED.iter().map(|(n, _)| *n).collect();
                serde::de::Error::custom(format!(
                    "unknown variant {n:?}: one of {}, or {{map, planner}}",
                    names.join(", ")
                ))
            }),
            VariantForm::Parts { map, planner } => Ok(Self { map, planner }),
        }
    }
}

#[cfg(feature = "schema")]
impl schemars::JsonSchema for Variant {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "Variant".into()
    }

    fn json_schema(generator: &mut schemars::SchemaGenerator) -> schemars::Schema {
        VariantForm::json_schema(generator)
    }
}

/// How a navigator in a building of several floors picks the floor to search next
/// when its own is searched out.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FloorOrder {
    /// Through the floor graph: a floor whose memory holds a same-category object
    /// first (retrieval on every floor), else the floor the shortest way through the
    /// links reaches.
    #[default]
    FloorGraph,
    /// Floor by floor in index order, memories kept per floor but never looked up
    /// across floors: the baseline.
    ByIndex,
}

impl std::fmt::Display for FloorOrder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::FloorGraph => "floor-graph",
            Self::ByIndex => "by-index",
        })
    }
}

/// What the long-horizon planner takes as a frontier point's chance of leading to the
/// target (greedy variants head for the best value and read neither).
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FrontierPrior {
    /// The value map at the point alone, as the paper: probabilities are the softmax
    /// of the values.
    #[default]
    Value,
    /// The value map and the frontier's length: probabilities proportional to its
    /// cells times `exp(value / tau)`. A frontier is the edge of unseen space, and a
    /// longer edge most often opens more of it than a gap a few cells wide.
    ValueAndLength,
}

impl FrontierPrior {
    /// The belief handed to the planner for a frontier point of `cells` cells whose
    /// value is `value`, with the softmax's temperature `tau`: `value + tau ln(cells)`
    /// for [`Self::ValueAndLength`] (a softmax of it is proportional to
    /// `cells exp(value / tau)`), `value` for [`Self::Value`]. A frontier of no cells
    /// counts as one.
    pub fn belief(self, value: f64, cells: usize, tau: f64) -> f64 {
        match self {
            Self::Value => value,
            Self::ValueAndLength => value + tau * (cells.max(1) as f64).ln(),
        }
    }
}

impl std::fmt::Display for FrontierPrior {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Value => "value",
            Self::ValueAndLength => "value-and-length",
        })
    }
}

/// What a stop at a verified object takes.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopRule {
    /// The verdict that made the object the target.
    FirstYes,
    /// A second verdict of yes on the object's views by the time the robot is there,
    /// when they have changed since the first (one more question a stop; a no sends
    /// the search on).
    #[default]
    SecondYes,
}

impl std::fmt::Display for StopRule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::FirstYes => "first-yes",
            Self::SecondYes => "second-yes",
        })
    }
}

/// Parameters of [`crate::Navigator`].
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NavigatorConfig {
    /// The method variant, by its name (`ssmg-lhp`, `ssmg-lhp-norevisit`,
    /// `ssmg-greedy`, `value-greedy`, `semantic-greedy`), or as `{map, planner}`.
    pub variant: Variant,
    /// The memory's layers.
    pub memory: MemoryConfig,
    /// Steps per subtask, the final stop included.
    pub step_budget: u32,
    /// Stop when the base is this close to the target object's box (ground plane) and
    /// the object is in view.
    pub stop_distance_m: f64,
    /// A frontier point or node counts as reached this close.
    pub reach_distance_m: f64,
    /// Distance of the lookahead point along the A* path.
    pub lookahead_m: f64,
    /// For a footprint that is not a disc: a step closer to an obstacle than the
    /// circumscribed radius costs up to `1 + inflation_weight` times its length (most
    /// at the inscribed radius), so paths keep to where the base can turn in place when
    /// there is room, as Nav2's inflation layer keeps them. 0 plans the shortest path
    /// the outline fits along. A disc ignores it.
    pub inflation_weight: f64,
    /// For a base that can reverse, m/s: where it can neither turn either way nor step
    /// forward (a base that is not a disc, wedged), it backs up at this speed for one
    /// control period (a velocity command, as Nav2's `BackUp` recovery), and again
    /// while the turn it wants is refused where it gets to, up to 8 times before it
    /// turns. 0: the base cannot reverse (Habitat's discrete actions), and a wedged
    /// base stays until its target is given up. A safety filter passes no reverse
    /// speed: behind one (`ssmg ros2`) it does nothing.
    pub backup_speed_mps: f64,
    /// Smallest frontier, cells.
    pub frontier_min_cells: usize,
    /// Frontier points handed to the planner each step (the highest-value ones).
    pub max_frontier_candidates: usize,
    /// Softmax temperature over value-map scores (0 to 1) of frontier points.
    pub value_tau: f64,
    /// Softmax temperature over reasoner beliefs (0 to 10) of junctions.
    pub belief_tau: f64,
    /// Turns of a spin in place at a revisited node (12 x 30° = 360°).
    pub spin_turns: u32,
    /// Steps without getting `progress_m` closer to a target before it is given up.
    pub stuck_steps: u32,
    /// What counts as progress, metres of path length.
    pub progress_m: f64,
    /// The memory graph is refreshed every this many steps (and on demand).
    pub graph_refresh_steps: u32,
    /// New candidates verified per step while exploring or revisiting.
    pub max_verifications_per_step: usize,
    /// While exploring or revisiting, a candidate judged already is asked about again
    /// (its views having changed) only this many steps after its last verdict: an
    /// object in view gains a view nearly every step, and a question per view was
    /// most of the questions asked. New candidates, a search of memory on a new goal,
    /// the candidates judged before a floor is left or a search ends, and a stop's
    /// second verdict wait for nothing, nor does a candidate the robot has come
    /// within 3 m of and to under half its distance at the last verdict (near views
    /// tell what far ones could not). 0 (the default) asks again at every change;
    /// 50 with reasoner batches of 64 (`ssmg eval --vlm-batch 64`) asks a quarter of the
    /// per-node count at an SPL within a standard error of the default on the
    /// generated, ROS-map and real sets (docs/research/README.md, "A wait that a near
    /// candidate does not wait out").
    pub reverify_after_steps: u32,
    /// Whether object-category goals are verified too (any instance counts, but the
    /// detector may be wrong).
    pub verify_object_goals: bool,
    /// Smallest confidence of a positive verification.
    pub min_verify_confidence: f64,
    /// Whether node prompts carry a bird's-eye picture.
    pub node_pictures: bool,
    /// The pictures' size and extent.
    pub picture: PictureConfig,
    /// Planner limits per solve.
    pub plan_budget: Budget,
    /// Reasoner questions per subtask (a batch of node beliefs is one question);
    /// `None` for no limit. When they are spent, node beliefs come from the value map
    /// and candidates are taken on the detector's word: the subtask goes on.
    pub vlm_budget: Option<u32>,
    /// Whether a node belief is kept across subtasks and reused when the same goal is
    /// asked about the node with an unchanged prompt (equal [`ssmg_vlm::GoalId`] and
    /// [`ssmg_vlm::NodeContext::digest`]), so that it costs no question.
    pub reuse_beliefs: bool,
    /// In a building of several floors, how the next floor is chosen.
    pub floor_order: FloorOrder,
    /// In a building of several floors, with [`FloorOrder::FloorGraph`]: every how many
    /// steps on a floor, while exploring or revisiting, the reasoner is asked which
    /// floor the target is on ([`ssmg_vlm::Reasoner::floor_beliefs`]). Its answer
    /// chooses the next floor and can send the robot off a floor it has not searched
    /// out. A question costs one of [`Self::vlm_budget`]; `None` never asks, and
    /// floors are then chosen by distance alone.
    pub floor_question_steps: Option<u32>,
    /// How much higher (on the 0 to 10 scale) another floor's belief must be than the
    /// robot's own floor's for the robot to leave a floor it has not searched out.
    pub floor_leave_margin: f64,
    /// Settings kept for the ablations that measured them, not for a robot: the
    /// records show they do not help (docs/decisions.md, "Experiments out of the way").
    pub experimental: Experimental,
}

/// Settings the records show do not help, kept so that the runs that measured them can
/// be made again. A robot leaves them at their defaults.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Experimental {
    /// Experimental. What the long-horizon planner reads as a frontier point's chance of leading to
    /// the target: the value map alone (the default, the paper's), or weighed by the
    /// frontier's length, which asked a fifth to a third fewer questions on three
    /// frozen sets, at an SPL within a standard error of the default on the one-floor
    /// sets and 1.3 below it on the buildings of several floors, and cost a seventh of
    /// the steps per second (docs/research/README.md, "Frontiers weighed by their length").
    pub frontier_prior: FrontierPrior,
    /// Experimental: the ablation of the second verdict. What a stop at a verified object
    /// takes: a second yes on the views gathered on the way (the default), or the first
    /// verdict alone (`first_yes`, the earlier rule).
    pub stop_rule: StopRule,
}

impl Default for NavigatorConfig {
    fn default() -> Self {
        Self {
            variant: Variant::FULL,
            memory: MemoryConfig::default(),
            step_budget: 500,
            stop_distance_m: 0.9,
            reach_distance_m: 0.35,
            lookahead_m: 0.75,
            inflation_weight: ssmg_plan::DEFAULT_INFLATION_WEIGHT,
            backup_speed_mps: 0.0,
            frontier_min_cells: 8,
            max_frontier_candidates: 8,
            value_tau: 0.1,
            belief_tau: 1.5,
            spin_turns: 12,
            stuck_steps: 20,
            progress_m: 0.2,
            graph_refresh_steps: 10,
            max_verifications_per_step: 2,
            reverify_after_steps: 0,
            verify_object_goals: true,
            min_verify_confidence: 0.5,
            node_pictures: true,
            picture: PictureConfig::default(),
            plan_budget: Budget::default(),
            vlm_budget: None,
            reuse_beliefs: true,
            floor_order: FloorOrder::FloorGraph,
            floor_question_steps: Some(100),
            floor_leave_margin: 2.0,
            experimental: Experimental::default(),
        }
    }
}

/// Reads a configuration from a parsed document (a YAML or JSON file's contents, a
/// Python dict), naming the key where it is wrong: `navigator.floor_leave_margin:
/// invalid type: string "high", expected f64`. Keys left out take their defaults; an
/// unknown key is an error naming it.
pub fn from_document<T: serde::de::DeserializeOwned>(
    document: serde_json::Value,
) -> Result<T, PolicyError> {
    if !document.is_object() {
        return Err(PolicyError::InvalidConfig(format!(
            "a configuration is a map of keys, not {document}"
        )));
    }
    serde_path_to_error::deserialize(document).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        PolicyError::InvalidConfig(if path == "." {
            inner.to_string()
        } else {
            format!("{path}: {inner}")
        })
    })
}

impl NavigatorConfig {
    /// A configuration from a parsed document ([`from_document`]), checked.
    pub fn from_document(document: serde_json::Value) -> Result<Self, PolicyError> {
        let c: Self = from_document(document)?;
        c.validate()?;
        Ok(c)
    }

    /// Checks the parameters.
    pub fn validate(&self) -> Result<(), PolicyError> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let (above_zero, at_least_one) = ("finite and above 0", "at least 1");
        let rules = [
            ("step_budget", self.step_budget > 0, at_least_one),
            ("stop_distance_m", pos(self.stop_distance_m), above_zero),
            ("reach_distance_m", pos(self.reach_distance_m), above_zero),
            ("lookahead_m", pos(self.lookahead_m), above_zero),
            (
                "inflation_weight",
                self.inflation_weight.is_finite() && self.inflation_weight >= 0.0,
                "finite and at least 0",
            ),
            (
                "backup_speed_mps",
                self.backup_speed_mps.is_finite() && self.backup_speed_mps >= 0.0,
                "finite and at least 0",
            ),
            (
                "max_frontier_candidates",
                self.max_frontier_candidates > 0,
                at_least_one,
            ),
            ("value_tau", pos(self.value_tau), above_zero),
            ("belief_tau", pos(self.belief_tau), above_zero),
            ("stuck_steps", self.stuck_steps > 0, at_least_one),
            ("progress_m", pos(self.progress_m), above_zero),
            (
                "graph_refresh_steps",
                self.graph_refresh_steps > 0,
                at_least_one,
            ),
            (
                "floor_question_steps",
                self.floor_question_steps != Some(0),
                "at least 1, or None",
            ),
            (
                "floor_leave_margin",
                self.floor_leave_margin.is_finite() && self.floor_leave_margin >= 0.0,
                "finite and at least 0",
            ),
            (
                "min_verify_confidence",
                (0.0..=1.0).contains(&self.min_verify_confidence),
                "0 to 1",
            ),
        ];
        if let Some((field, _, rule)) = rules.into_iter().find(|r| !r.1) {
            return Err(PolicyError::InvalidConfig(format!(
                "NavigatorConfig::{field} must be {rule}"
            )));
        }
        self.picture.validate()?;
        // The outline is checked here, where a file's error can name its key, not only
        // when a map is built.
        self.memory.occupancy.footprint().map_err(|e| {
            PolicyError::InvalidConfig(format!("NavigatorConfig::memory.occupancy.footprint: {e}"))
        })?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_footprint_that_is_no_convex_polygon_is_a_config_error_naming_it() {
        let mut c = NavigatorConfig::default();
        c.memory.occupancy.footprint = vec![[0.3, 0.0], [-0.2, 0.2], [-0.05, 0.0], [-0.2, -0.2]];
        let e = c.validate().unwrap_err().to_string();
        assert!(
            e.contains("memory.occupancy.footprint") && e.contains("convex"),
            "{e}"
        );
        c.memory.occupancy.footprint = vec![[0.25, 0.2], [-0.25, 0.2], [-0.25, -0.2], [0.25, -0.2]];
        assert!(c.validate().is_ok());
    }

    #[test]
    fn every_named_variant_round_trips_and_the_flags_follow_the_ablation() {
        for (n, v) in Variant::NAMED {
            assert_eq!(Variant::by_name(n), Some(v));
            assert_eq!(v.name(), Some(n));
        }
        assert_eq!(Variant::by_name("nope"), None);
        let v = |n| Variant::by_name(n).unwrap();
        assert!(v("ssmg-lhp").revisits() && v("ssmg-lhp").long_horizon());
        assert!(!v("ssmg-lhp-norevisit").revisits() && v("ssmg-lhp-norevisit").long_horizon());
        assert!(v("ssmg-greedy").revisits() && !v("ssmg-greedy").long_horizon());
        assert!(!v("value-greedy").keeps_memory() && !v("value-greedy").uses_graph());
        assert!(v("semantic-greedy").keeps_memory() && !v("semantic-greedy").uses_graph());
    }

    #[test]
    fn the_default_configuration_round_trips_through_a_document() {
        let c = NavigatorConfig::default();
        let doc = serde_json::to_value(&c).unwrap();
        assert_eq!(doc["variant"], "ssmg-lhp");
        assert_eq!(doc["floor_order"], "floor_graph");
        assert_eq!(doc["plan_budget"]["time_limit_s"], serde_json::Value::Null);
        assert_eq!(NavigatorConfig::from_document(doc).unwrap(), c);
        // Every part left out takes its default; a combination without a name is its parts.
        let odd = serde_json::json!({
            "variant": {"map": "semantic_map", "planner": "lhp"},
            "memory": {"occupancy": {"max_depth_m": 4.0}},
            "plan_budget": {"time_limit_s": 0.25},
        });
        let c = NavigatorConfig::from_document(odd).unwrap();
        assert_eq!(c.variant.map, MapVariant::SemanticMap);
        assert_eq!(c.variant.name(), None);
        assert!((c.memory.occupancy.max_depth_m - 4.0).abs() < 1e-6);
        assert_eq!(
            c.plan_budget.time_limit,
            Some(std::time::Duration::from_millis(250))
        );
        let back = serde_json::to_value(&c).unwrap();
        assert_eq!(NavigatorConfig::from_document(back).unwrap(), c);
    }

    #[test]
    fn a_bad_key_is_one_error_naming_it_and_its_place() {
        let err = |doc: serde_json::Value| {
            NavigatorConfig::from_document(doc).map_or_else(|e| e.to_string(), |c| format!("{c:?}"))
        };
        let e = err(serde_json::json!({"floor_leave_margin": "high"}));
        assert!(
            e.contains("floor_leave_margin: invalid type: string \"high\""),
            "{e}"
        );
        let e = err(serde_json::json!({"memory": {"occupancy": {"max_depth": 4.0}}}));
        assert!(
            e.contains("memory.occupancy.max_depth: unknown field `max_depth`"),
            "{e}"
        );
        let e = err(serde_json::json!({"variant": "ssmg-best"}));
        assert!(e.contains("variant") && e.contains("ssmg-lhp"), "{e}");
        let e = err(serde_json::json!({"plan_budget": {"time_limit_s": -1.0}}));
        assert!(e.contains("plan_budget.time_limit_s"), "{e}");
        // Well-typed but out of range: the constructor's check names it.
        let e = err(serde_json::json!({"value_tau": 0.0}));
        assert!(e.contains("value_tau must be finite and above 0"), "{e}");
        let e = err(serde_json::json!(["not", "a", "map"]));
        assert!(e.contains("a configuration is a map of keys"), "{e}");
    }

    #[test]
    fn bad_parameters_are_rejected() {
        assert!(NavigatorConfig::default().validate().is_ok());
        let bad = NavigatorConfig {
            value_tau: 0.0,
            ..NavigatorConfig::default()
        };
        let e = bad
            .validate()
            .map_or_else(|e| e.to_string(), |()| String::new());
        assert!(e.contains("value_tau must be finite and above 0"), "{e}");
        assert!(!e.contains("NavigatorConfig {"), "no Debug dump: {e}");
        let bad = NavigatorConfig {
            step_budget: 0,
            min_verify_confidence: f64::NAN,
            ..NavigatorConfig::default()
        };
        let e = bad
            .validate()
            .map_or_else(|e| e.to_string(), |()| String::new());
        assert!(e.contains("step_budget must be at least 1"), "{e}");
        for (bad, field) in [
            (
                NavigatorConfig {
                    floor_question_steps: Some(0),
                    ..NavigatorConfig::default()
                },
                "floor_question_steps",
            ),
            (
                NavigatorConfig {
                    floor_leave_margin: f64::NAN,
                    ..NavigatorConfig::default()
                },
                "floor_leave_margin",
            ),
            (
                NavigatorConfig {
                    floor_leave_margin: -1.0,
                    ..NavigatorConfig::default()
                },
                "floor_leave_margin",
            ),
            (
                NavigatorConfig {
                    inflation_weight: -0.5,
                    ..NavigatorConfig::default()
                },
                "inflation_weight",
            ),
            (
                NavigatorConfig {
                    inflation_weight: f64::INFINITY,
                    ..NavigatorConfig::default()
                },
                "inflation_weight",
            ),
            (
                NavigatorConfig {
                    backup_speed_mps: f64::NAN,
                    ..NavigatorConfig::default()
                },
                "backup_speed_mps",
            ),
            (
                NavigatorConfig {
                    backup_speed_mps: -0.2,
                    ..NavigatorConfig::default()
                },
                "backup_speed_mps",
            ),
        ] {
            let e = bad
                .validate()
                .map_or_else(|e| e.to_string(), |()| String::new());
            assert!(e.contains(field), "{field}: {e}");
        }
        let never = NavigatorConfig {
            floor_question_steps: None,
            ..NavigatorConfig::default()
        };
        assert!(never.validate().is_ok());
    }
}
