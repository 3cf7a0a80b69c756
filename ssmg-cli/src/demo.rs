//! `ssmg demo` and `ssmg bench`.

use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};

use crate::args::{BenchArgs, BenchTarget, DemoArgs, Resolution, check_server, vlm_reasoner};
use crate::partial::Partial;
use ssmg_map::{
    Detector as _, ObjectMap, ObjectMapConfig, OccupancyConfig, OccupancyGrid,
    RelevanceScorer as _, ValueMap,
};
use ssmg_policy::{Driver as _, NavigatorConfig};
use ssmg_sim::demo::DemoObserver;
use ssmg_sim::eval::{episode_in, is_generated};
use ssmg_sim::log::McapLog;
use ssmg_sim::sim::{
    BaseNoise, EpisodeNavigator, GoalKind, Labels, ReasonerQuality, SimBase, SimConfig,
    SimDetector, SimReasoner, SimScorer, base_for, reach_for_budget,
};
use ssmg_sim::world::{BuildingKind, generate};
use ssmg_vlm::{Reasoner, ReasonerConfig};

fn reasoner(o: &DemoArgs, questions: ReasonerConfig) -> Result<Box<dyn Reasoner + Send>> {
    Ok(match o.vlm.openai()? {
        None => Box::new(SimReasoner {
            batch_size: questions.batch_size,
            ..SimReasoner::new(o.seed, ReasonerQuality::STRONG)
        }),
        Some(config) => {
            check_server(&config)?;
            vlm_reasoner(&config, questions)?
        }
    })
}

/// The navigator's configuration: defaults, then `--config`'s `navigator` section,
/// then the flags given; and how the reasoner is asked.
fn navigator_config(o: &DemoArgs) -> Result<(NavigatorConfig, ReasonerConfig)> {
    let file = crate::config::load(o.config.as_deref())?.config;
    let mut c = o.vlm.ask.navigator(&file.navigator);
    if let Some(budget) = o.budget {
        c.step_budget = budget;
    }
    if c.step_budget == 0 {
        bail!("--budget must be at least 1");
    }
    crate::config::check_navigator(&c)?;
    Ok((c, o.vlm.ask.questions(&file.questions)))
}

pub fn run(o: &DemoArgs) -> Result<()> {
    let started = Instant::now();
    let Resolution {
        width: w,
        height: h,
    } = o.camera;
    let (config, questions) = navigator_config(o)?;
    let sim = SimConfig::at(w, h)?;
    let episode = episode(o, &sim, config.step_budget)?;
    let n = episode.goals.len();
    // Every argument is checked before anything is written.
    let reasoner = reasoner(o, questions)?;
    let perception = o.vlm.perception_parts()?;
    std::fs::create_dir_all(&o.out)
        .with_context(|| format!("{}: cannot create the output folder", o.out.display()))?;
    let mcap_path = o.out.join("ssmg-demo.mcap");
    let png_path = o.out.join("ssmg-demo.png");
    let mut base = base_for(&episode, sim.camera, BaseNoise::default(), o.seed)?;
    base.set_depth_noise(ssmg_sim::sim::DepthNoise::of(o.sensor, o.seed));
    let mut nav = EpisodeNavigator::for_episode(&episode, &base, &sim, reasoner, o.seed)
        .config(config)
        .build()?;
    // Both outputs are put in place only when whole (an interrupt removes them).
    let mcap_out = Partial::new(&mcap_path);
    let png_out = Partial::new(&png_path);
    let mut log = McapLog::create(mcap_out.path())
        .with_context(|| format!("{}: cannot write", mcap_path.display()))?;
    if let Some(f) = &episode.floors {
        let elevations: Vec<f64> = f.building.floors().iter().map(|f| f.elevation_m).collect();
        log.set_floors(&elevations);
    }
    emit!(
        "ssmg demo: {}, {n} subtasks, seed {}",
        describe(&episode),
        o.seed
    )?;
    let mut observer = DemoObserver::new(Some(log), n, true);
    // The model server's perception parts in place of the simulator's, if asked.
    let parts = perception
        .map(|make| make())
        .transpose()?
        .unwrap_or_default();
    let records = parts.run(&episode, &mut nav, &mut base, &sim, &mut observer)?;
    observer.bar.finish_and_clear();
    let counts = observer
        .log
        .take()
        .map(McapLog::finish)
        .transpose()?
        .unwrap_or_default();
    let picture = ssmg_sim::render::navigator_png(&episode, &nav, &observer.trajectories);
    picture
        .save(png_out.path())
        .with_context(|| format!("{}: cannot write", png_path.display()))?;
    mcap_out.commit()?;
    png_out.commit()?;
    // The outputs are whole; a stdout that failed mid-episode is reported now.
    if let Some(e) = observer.stdout_error.take() {
        return Err(anyhow::Error::new(e).context("stdout"));
    }
    let done = records.iter().filter(|r| r.success).count();
    let spl = records.iter().map(|r| r.spl).sum::<f64>() / records.len().max(1) as f64;
    let steps: u32 = records.iter().map(|r| r.steps).sum();
    let calls: u32 = records.iter().map(|r| r.vlm_calls).sum();
    let failed: u32 = records.iter().map(|r| r.vlm_failed).sum();
    if failed > 0 {
        eprintln!(
            "warning: {failed} of {calls} VLM calls failed; the navigator used its fallbacks"
        );
    }
    let (median_ms, p99_ms) = observer.step_percentiles().unwrap_or((0.0, 0.0));
    emit!(
        "summary: {done}/{} subtasks succeeded (s-SR {:.2}), SPL {spl:.3}, {steps} steps, {calls} VLM calls ({failed} failed), {:.1} s; navigator step median {median_ms:.1} ms, p99 {p99_ms:.1} ms",
        records.len(),
        done as f64 / records.len().max(1) as f64,
        started.elapsed().as_secs_f64()
    )?;
    emit!(
        "wrote {} ({} messages) and {}",
        mcap_path.display(),
        counts.values().sum::<u64>(),
        png_path.display()
    )?;
    Ok(())
}

/// The demo's episode: in its floorplan or building, `--subtasks` goals the budget can
/// reach.
fn episode(o: &DemoArgs, sim: &SimConfig, budget: u32) -> Result<ssmg_sim::sim::Episode> {
    let floorplan = o
        .floorplan
        .as_ref()
        .map_or_else(|| "generated:house".to_owned(), |p| p.display().to_string());
    if floorplan.starts_with("generated:") && !is_generated(&floorplan) {
        bail!("{floorplan}: expected generated:house, generated:office or generated:building");
    }
    let n = o.subtasks.unwrap_or(6 + (o.seed % 3) as usize);
    if n == 0 || n > 50 {
        bail!("--subtasks {n}: expected 1 to 50");
    }
    let kinds = [GoalKind::Object, GoalKind::Description, GoalKind::Image];
    // Targets the budget can reach, as in generated sets (docs/decisions.md).
    let reach_m = reach_for_budget(budget);
    episode_in(&floorplan, o.seed, n, &kinds, &sim.camera, reach_m)
        .with_context(|| format!("{floorplan}: cannot build a world"))?
        .with_context(|| {
            format!(
                "{floorplan}: too few reachable objects for {n} subtasks within {reach_m:.1} m of each other (--budget {budget})"
            )
        })
}

/// The episode's building for people: its source, rooms, objects, floors.
fn describe(episode: &ssmg_sim::sim::Episode) -> String {
    let w = &episode.world;
    match &episode.floors {
        None => format!(
            "{} ({} rooms, {} objects)",
            w.source,
            w.rooms.len(),
            w.objects.len()
        ),
        Some(f) => format!(
            "{} ({} rooms, {} objects, {} floors and {} connectors)",
            f.building.source,
            w.rooms.len(),
            w.objects.len(),
            f.building.floors().len(),
            f.building.connectors().len()
        ),
    }
}

/// `ssmg bench map`: integrates simulated 640 x 480 frames along a walk through a
/// generated house into the occupancy, value and object maps; the median per frame.
pub fn bench(a: &BenchArgs) -> Result<()> {
    let BenchArgs {
        what: BenchTarget::Map,
        frames,
        json,
    } = *a;
    if frames == 0 {
        bail!("--frames must be at least 1");
    }
    let world = Arc::new(generate(BuildingKind::House, 11)?);
    let sim = SimConfig::at(640, 480)?;
    let main = world.main_component();
    let cells: Vec<usize> = (0..main.spec().len()).filter(|&i| main.data()[i]).collect();
    let mut rng = ssmg_sim::rng::Rng::new(5);
    let spec = *world.spec();
    let mut occ = OccupancyGrid::new(spec, OccupancyConfig::default())?;
    let mut value = ValueMap::new(spec);
    let mut objects = ObjectMap::new(ObjectMapConfig::default())?;
    let mut times = Vec::with_capacity(frames);
    for _ in 0..frames {
        let c = spec.cell_at(*rng.pick(&cells).context("no free cell")?);
        let p = spec.cell_center(c);
        let mut base = SimBase::new(
            world.clone(),
            sim.camera,
            ssmg_policy::Pose2::new(p.x, p.y, rng.range(-3.1, 3.1)),
            BaseNoise::default(),
            0,
        );
        let obs = base.observe()?;
        let labels = Labels::of(&world);
        let mut detector = SimDetector::new(base.tap(), labels.clone(), 0);
        let mut scorer = SimScorer {
            tap: base.tap(),
            labels,
        };
        // The models' own time is not the maps': detect and score first.
        let detections = detector.detect(&obs.observation)?;
        let score = scorer.score_target(&obs.observation, "chair")?;
        let t = Instant::now();
        let footprint = occ.integrate(&obs.observation.frame)?;
        value.fuse(&footprint, score)?;
        for d in &detections {
            objects.fuse_detection(d, &obs.observation.frame, String::new(), None)?;
        }
        times.push(t.elapsed().as_secs_f64() * 1e6);
    }
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    if json {
        emit!(
            "{}",
            serde_json::json!({ "frames": frames, "median_us_per_frame": median })
        )?;
    } else {
        emit!("{frames} frames of 640 x 480: median {median:.0} us per frame")?;
    }
    Ok(())
}
