//! GOAT-style goals on a world: an object category, a description of one instance,
//! or a picture of it; and the viewpoints that count as reaching it.

use nalgebra::Point2;
use serde::{Deserialize, Serialize};
use ssmg_map::{Cell, Grid};
use ssmg_policy::NavGoal;
use ssmg_vlm::Goal;

use super::camera::Camera;
use super::models::{Labels, look_alikes, view_caption};
use crate::world::World;

/// Which modality.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GoalKind {
    /// A category: any instance counts.
    Object,
    /// One instance, in words.
    Description,
    /// One instance, in a picture.
    Image,
}

impl GoalKind {
    /// `object`, `description`, `image`.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Object => "object",
            Self::Description => "description",
            Self::Image => "image",
        }
    }
}

/// A goal with its ground truth.
#[derive(Debug, Clone)]
pub struct TaskGoal {
    /// Modality.
    pub kind: GoalKind,
    /// What the navigator is given.
    pub goal: NavGoal,
    /// The instances that count.
    pub targets: Vec<u32>,
    /// Where the robot may stop: navigable cells within `viewpoint_radius_m` of a
    /// target with a line of sight to it.
    pub viewpoints: Vec<Point2<f64>>,
    /// For a description, the other instances its words fit as well as the target's
    /// (the simulated verifier's rule, given views of each instance, its room and its
    /// room's objects): reaching one is not a success, and records say when a stop
    /// was there ([`crate::sim::SubtaskRecord::at_look_alike`]). Empty for category
    /// goals and pictures, and until [`Self::with_look_alikes`].
    pub look_alikes: Vec<u32>,
    /// The viewpoints of the look-alikes.
    pub look_alike_viewpoints: Vec<Point2<f64>>,
}

impl TaskGoal {
    /// The goal with its look-alikes and their viewpoints filled in (descriptions of one
    /// instance; other goals have none). Done once a goal is chosen: the scan is over
    /// every pair of the world's objects.
    #[must_use]
    pub fn with_look_alikes(mut self, world: &World, main: &Grid<bool>) -> Self {
        let [id] = self.targets[..] else {
            return self;
        };
        self.look_alikes = look_alikes(world, &self.goal.goal, id);
        self.look_alike_viewpoints = self
            .look_alikes
            .iter()
            .flat_map(|&o| viewpoints(world, main, o))
            .collect();
        self
    }

    /// One line for people.
    pub fn describe(&self) -> String {
        match &self.goal.goal {
            Goal::Object { category } => format!("object: {category}"),
            Goal::Description { text } => format!("description: {text}"),
            Goal::Image { caption, .. } => {
                format!("image: {}", caption.as_deref().unwrap_or("(no caption)"))
            }
        }
    }
}

/// Viewpoints are within this distance of the object's footprint.
pub const VIEWPOINT_RADIUS_M: f64 = 1.0;

/// The viewpoints of an object: main-component navigable cells within
/// [`VIEWPOINT_RADIUS_M`] of its footprint that see its centre past the walls.
pub fn viewpoints(world: &World, main: &Grid<bool>, id: u32) -> Vec<Point2<f64>> {
    world.viewpoints(main, id, VIEWPOINT_RADIUS_M)
}

/// Any instance of a category.
pub fn object_goal(world: &World, main: &Grid<bool>, category: &str) -> TaskGoal {
    let targets: Vec<u32> = world
        .objects
        .iter()
        .filter(|o| o.category == category)
        .map(|o| o.id)
        .collect();
    let viewpoints = targets
        .iter()
        .flat_map(|&t| viewpoints(world, main, t))
        .collect();
    TaskGoal {
        kind: GoalKind::Object,
        goal: NavGoal::object(category),
        targets,
        viewpoints,
        look_alikes: Vec::new(),
        look_alike_viewpoints: Vec::new(),
    }
}

/// One instance by its looks, its room and the nearest other object: "the red wooden
/// chair in the kitchen, next to the dining table".
pub fn description_goal(world: &World, main: &Grid<bool>, id: u32) -> Option<TaskGoal> {
    let o = world.objects.get(id as usize)?;
    let room = world.rooms.get(o.room).map_or("room", |r| r.kind.name());
    let near = world
        .objects
        .iter()
        .filter(|p| p.id != id && p.category != o.category && p.room == o.room)
        .min_by(|a, b| {
            a.center_xy()
                .coords
                .metric_distance(&o.center_xy().coords)
                .total_cmp(&b.center_xy().coords.metric_distance(&o.center_xy().coords))
        });
    let text = match near {
        Some(n) => format!(
            "the {} {} {} in the {room}, next to the {}",
            o.color, o.material, o.category, n.category
        ),
        None => format!(
            "the {} {} {} in the {room}",
            o.color, o.material, o.category
        ),
    };
    Some(TaskGoal {
        kind: GoalKind::Description,
        goal: NavGoal {
            goal: Goal::Description { text },
            category: o.category.clone(),
        },
        targets: vec![id],
        viewpoints: viewpoints(world, main, id),
        look_alikes: Vec::new(),
        look_alike_viewpoints: Vec::new(),
    })
}

/// One instance by a picture taken from a viewpoint facing it (1 to 2.5 m away), with
/// the caption of what is visible in it (the target first).
pub fn image_goal(world: &World, main: &Grid<bool>, id: u32, camera: &Camera) -> Option<TaskGoal> {
    let o = world.objects.get(id as usize)?;
    let spec = world.spec();
    let centre = o.center_xy();
    let r = (2.5 / spec.resolution_m()).ceil() as i64;
    let (cx, cy) = spec.signed_cell_of(centre)?;
    // The farthest main-component cell within 2.5 m that sees it (a picture with
    // context), over every other cell of the window from its corner.
    let on_lattice = |c: Cell| (c.ix as i64 - cx + r) % 2 == 0 && (c.iy as i64 - cy + r) % 2 == 0;
    let mut best: Option<(f64, Point2<f64>)> = None;
    let window = spec.window_around(centre, r as usize);
    for c in window
        .into_iter()
        .flat_map(|w| w.cells())
        .filter(|&c| on_lattice(c))
    {
        let p = spec.cell_center(c);
        let d = o.distance_xy(p);
        if main[c]
            && (1.0..=2.5).contains(&d)
            && world.line_of_sight(p, centre)
            && best.is_none_or(|(bd, _)| d > bd)
        {
            best = Some((d, p));
        }
    }
    let (_, at) = best?;
    let yaw = (centre.y - at.y).atan2(centre.x - at.x);
    let render = camera.render(world, [at.x, at.y], yaw).ok()?;
    let labels = Labels::of(world);
    let target_phrase = o.phrase();
    let context = view_caption(&render, &labels, 3);
    let caption = format!("{target_phrase}; the picture shows {context}");
    let png = ssmg_graph::rgb_png(&render.rgb).ok()?;
    Some(TaskGoal {
        kind: GoalKind::Image,
        goal: NavGoal {
            goal: Goal::Image {
                png,
                caption: Some(caption),
            },
            category: o.category.clone(),
        },
        targets: vec![id],
        viewpoints: viewpoints(world, main, id),
        look_alikes: Vec::new(),
        look_alike_viewpoints: Vec::new(),
    })
}
