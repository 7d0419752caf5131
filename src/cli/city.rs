//! `usdstereo city`: a procedural city that fills the stereo frustum to
//! `sff`, as a layer (and optionally a top view).

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use serde_json::json;

use super::progress::{self, Progress, Timings};
use super::{check_output, CliError, ShotArgs, EXIT_OK};
use crate::city::limits::{self, LimitSource, ZMin};
use crate::bridge::bounds::BoundsRequest;
use crate::city::record::{CityRecord, KeepOutRecord, RunInputs};
use crate::city::{self, layer as city_layer, CityParams};
use crate::shot::{default_output, shot_metadata, Read, Shot};

#[derive(Args, Debug)]
pub struct CityArgs {
    #[command(flatten)]
    shot: ShotArgs,
    /// Output layer (default: <stage stem>.city.usda next to the stage).
    #[arg(long, short)]
    output: Option<PathBuf>,
    /// Stereoscopic frustum filling: geometry stays within sff · z_MPP.
    #[arg(long, default_value_t = 0.95, allow_negative_numbers = true)]
    sff: f64,
    /// The near end of the depth range: near (clipping plane), convergence
    /// (nothing in front of the screen), budget (stereo:maxNegativeParallax)
    /// or a distance in scene units.
    #[arg(long, default_value = "near", value_parser = |s: &str| s.parse::<ZMin>(), allow_negative_numbers = true)]
    zmin: ZMin,
    /// Where the city ends on frames whose z_MPP is infinite (scene units;
    /// default: the far clipping plane).
    #[arg(long, allow_negative_numbers = true)]
    max_depth: Option<f64>,
    /// Random seed: the same seed and parameters give the same layer, byte for byte.
    #[arg(long, default_value_t = CityParams::default().seed)]
    seed: u64,
    /// Buildings per area, as a multiple of the default (lots shrink by its square root).
    #[arg(long, default_value_t = CityParams::default().density, allow_negative_numbers = true)]
    density: f64,
    /// Street grid pitch in metres (a block and its street).
    #[arg(long, default_value_t = CityParams::default().block_size_m, allow_negative_numbers = true)]
    block_size: f64,
    /// Street width in metres.
    #[arg(long, default_value_t = CityParams::default().street_width_m, allow_negative_numbers = true)]
    street_width: f64,
    /// Lot frontage range in metres.
    #[arg(long, default_value_t = CityParams::default().lot_width_min_m, allow_negative_numbers = true)]
    lot_width_min: f64,
    #[arg(long, default_value_t = CityParams::default().lot_width_max_m, allow_negative_numbers = true)]
    lot_width_max: f64,
    /// Building heights at the edge and downtown, in metres.
    #[arg(long, default_value_t = CityParams::default().height_min_m, allow_negative_numbers = true)]
    height_min: f64,
    #[arg(long, default_value_t = CityParams::default().height_max_m, allow_negative_numbers = true)]
    height_max: f64,
    /// Multiplies every length of the city: auto (full size for a depth
    /// range of 900 m or more, smaller for shallower shots) or a number.
    #[arg(long, default_value = "auto", value_parser = parse_scale)]
    scale: Scale,
    /// Height of the ground plane along the stage's up axis, in scene units.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    ground_height: f64,
    /// Also draw the city from above, with the eye frusta and the limit (PNG).
    #[arg(long)]
    top_view: Option<PathBuf>,
    /// Margin in metres around each of the set's prims the city keeps out of.
    #[arg(long, default_value_t = CityParams::default().set_margin_m, allow_negative_numbers = true)]
    set_margin: f64,
    /// Also keep out of this prim's bounds (its whole subtree, on every
    /// frame); repeatable. Works with --no-keep-out too.
    #[arg(long, value_name = "PRIM")]
    keep_out: Vec<String>,
    /// Do not keep out of the shot's set: the city is the whole environment
    /// (the paper's behaviour). The clearance and --keep-out still apply.
    #[arg(long)]
    no_keep_out: bool,
    /// No city geometry within this many metres of either eye on any frame.
    #[arg(long, default_value_t = CityParams::default().clearance_m, allow_negative_numbers = true)]
    clearance: f64,
    /// Stop (before generating) when the city would have more buildings.
    #[arg(long, default_value_t = CityParams::default().max_buildings)]
    max_buildings: usize,
    /// Stop (before generating) when the city would lay out more street
    /// blocks (the layer's prims grow with them).
    #[arg(long, default_value_t = CityParams::default().max_blocks)]
    max_blocks: usize,
}

/// `--scale`: automatic, or a factor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Scale {
    Auto,
    Fixed(f64),
}

fn parse_scale(s: &str) -> Result<Scale, String> {
    if s == "auto" {
        return Ok(Scale::Auto);
    }
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(Scale::Fixed(v)),
        _ => Err(format!("'{s}' is not auto or a number > 0")),
    }
}

pub fn run(a: CityArgs) -> Result<u8, CliError> {
    let output = a.output.clone().unwrap_or_else(|| default_output(&a.shot.stage, "city"));
    check_output(&a.shot.stage, &output)?;
    if let Some(png) = &a.top_view {
        super::check_writable(png, "--top-view")?;
    }
    let mut params = CityParams {
        seed: a.seed,
        density: a.density,
        block_size_m: a.block_size,
        street_width_m: a.street_width,
        lot_width_min_m: a.lot_width_min,
        lot_width_max_m: a.lot_width_max,
        height_min_m: a.height_min,
        height_max_m: a.height_max,
        ground_height: a.ground_height,
        clearance_m: a.clearance,
        set_margin_m: a.set_margin,
        max_buildings: a.max_buildings,
        max_blocks: a.max_blocks,
        ..CityParams::default()
    };
    // Parameters are checked before the (slower) shot is read.
    let bad = |e: limits::LimitError| CliError::Usage(e.to_string());
    if !(0.0..=1.0).contains(&a.sff) {
        return Err(bad(limits::LimitError::BadSff(a.sff)));
    }
    let t0 = Instant::now();
    let Shot { mut bridge, scene, rigs, read_seconds, options, .. } = super::load_shot(&a.shot, a.shot.options()?, Read::RigOnly)?;
    let camera = scene.rig.anchor_path().to_string();
    let request = options.request();
    let measure = BoundsRequest { set: !a.no_keep_out, exclude: vec![camera.clone()], keep_out: a.keep_out.clone() };
    let set = bridge.world_bounds(&request, &measure)?;
    let frame_limits = limits::frame_limits(&rigs, a.sff, a.zmin, a.max_depth, &camera).map_err(bad)?;
    params.scale = match a.scale {
        Scale::Fixed(v) => v,
        Scale::Auto => city::auto_scale(&frame_limits, scene.stage.meters_per_unit).0,
    };
    let t_gen = Instant::now();
    let generating = Progress::start(&a.shot, "generating the city", None);
    let city = city::generate(&rigs, frame_limits, scene.stage.up_axis, scene.stage.meters_per_unit, &params, &set)
        .map_err(|e| CliError::Usage(format!("{}: {e}", a.shot.stage.display())))?;
    generating.finish();
    let gen_seconds = t_gen.elapsed().as_secs_f64();
    let far_frames: Vec<f64> = city.limits.iter().filter(|l| l.source != LimitSource::Parallax).map(|l| l.time).collect();
    let record = CityRecord::new(
        &city,
        &params,
        &RunInputs {
            stage: &a.shot.stage.to_string_lossy(),
            camera: &camera,
            frames: [scene.frames.first().copied(), scene.frames.last().copied()],
            sff: a.sff,
            z_min: a.zmin,
            max_depth: a.max_depth,
            screen_width: a.shot.screen_width,
            max_parallax: a.shot.max_parallax,
            composition: &scene.stage.composition,
            resolve: &options.resolve,
            keep_out: KeepOutRecord { set: !a.no_keep_out, prims: a.keep_out.join(" "), set_margin: a.set_margin, clearance: a.clearance },
        },
    );
    let parameters = serde_json::to_value(&record).expect("the city record serialises");
    let metadata = shot_metadata(&scene, "A procedural city that fills the stereo frustum, by usdstereo city.", json!({}));
    let t_write = Instant::now();
    let writing = Progress::start(&a.shot, &format!("writing {}", output.display()), None);
    let layer = city_layer::build(&city, metadata, parameters);
    bridge.write_layer(&output, &layer)?;
    if let Some(png) = &a.top_view {
        city::topview::write(&city, &rigs, png).map_err(|e| CliError::Usage(e.to_string()))?;
    }
    writing.finish();
    let timings = Timings { read_s: read_seconds, detect_s: 0.0, write_s: t_write.elapsed().as_secs_f64(), extra: vec![("generate_s", gen_seconds)] };
    if !a.shot.quiet {
        let (points, tris) = city.approximate_size();
        println!(
            "usdstereo: wrote {} ({} blocks, {} buildings, ~{} points, ~{} triangles; camera {})",
            output.display(),
            city.blocks.len(),
            city.building_count(),
            points,
            tris,
            camera
        );
        let lim = &city.limits;
        println!(
            "  sff {}: limit {:.1}..{:.1} scene units ({} lots: {} left out, {} shortened by the rule)",
            a.sff,
            lim.iter().map(|l| l.limit).fold(f64::INFINITY, f64::min),
            lim.iter().map(|l| l.limit).fold(f64::NEG_INFINITY, f64::max),
            city.lots,
            city.left_out,
            city.shortened
        );
        if a.scale == Scale::Auto {
            let (_, depth_m) = city::auto_scale(&city.limits, scene.stage.meters_per_unit);
            println!("  city scale {:.3} (auto, from the whole shot: the median limit over {} frames is {depth_m:.0} m; --scale to choose)", params.scale, lim.len());
        } else if params.scale != 1.0 {
            println!("  city scale {:.3}", params.scale);
        }
        let k = &city.keep_out;
        println!(
            "  kept out of {} set prims ({} flat ground: no streets over them){}, {} m around both eyes on every frame; {} grid cells laid out ({} survey nodes)",
            k.set_prims - a.keep_out.len(),
            k.flat_prims,
            if a.keep_out.is_empty() { String::new() } else { format!(" and {} --keep-out prims", a.keep_out.len()) },
            a.clearance,
            city.cells,
            city.survey_nodes
        );
        if !far_frames.is_empty() {
            println!(
                "  z_MPP is infinite (or past the far plane) on {} of {} frames: there the limit is {}",
                far_frames.len(),
                lim.len(),
                if a.max_depth.is_some() { "--max-depth" } else { "the far clipping plane (use --max-depth to choose)" }
            );
        }
        if let Some(png) = &a.top_view {
            println!("  top view: {}", png.display());
        }
    }
    super::print_composition_summary(&a.shot, &scene.stage.composition);
    progress::report(&a.shot, Some(&bridge), t0, &timings)?;
    Ok(EXIT_OK)
}
