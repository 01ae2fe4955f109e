//! `bvip-planner`: the global path planning service. Gets the map from the mapping service (a query,
//! then map updates), plans from the person's position to each goal (Dijkstra → LOPS → WRPS → spline),
//! publishes the path when it changes and the person's waypoints at the control rate with the guide's
//! status (its watch over the pair's progress, stalls and recoveries), and answers `srv/plan` queries. The algorithms live in the library; this file only wires them to the bus.

use std::time::Duration;

use bvip_bus::topics;
use bvip_msgs::{self as msgs, HeaderStamper};
use bvip_node::Runtime;
use bvip_planner::service::{PlannerCore, REPLAN_RETRY_S};
use bvip_planner::{Config, SERVICE};
use clap::Parser;

/// Global path planning: Dijkstra on the grid, LOPS/WRPS smoothing, spline interpolation (IPS) and the
/// speed-adaptive waypoint selector.
#[derive(Debug, Parser)]
#[command(name = "bvip-planner", version)]
struct Cli {
    #[command(flatten)]
    node: bvip_node::NodeArgs,
}

/// The core and the stamps of what it publishes.
struct Planner {
    core: PlannerCore,
    path_stamper: HeaderStamper,
    waypoint_stamper: HeaderStamper,
    status_stamper: HeaderStamper,
    reply_stamper: HeaderStamper,
    /// The guide's state last said in the log.
    said: Option<(msgs::GuideState, msgs::GuideRecovery)>,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let (node, config) =
        bvip_node::start::<Config>(SERVICE, env!("CARGO_PKG_VERSION"), &cli.node).await?;
    let settings = config.service;
    settings.validate()?;
    let robot_id = node.bus().keys().robot_id().to_owned();
    let period = Duration::from_secs_f64(1.0 / settings.waypoint_rate_hz);
    let mut rt = Runtime::new(node);
    let path_out = rt.output(topics::PATH).await?;
    let waypoints_out = rt.output(topics::WAYPOINTS).await?;
    let status_out = rt.output(topics::GUIDE_STATUS).await?;
    rt.on_map(|p: &mut Planner, map, _| {
        p.core.on_map(&map)?;
        tracing::info!(width = map.width, height = map.height, source = %map.source, "map received");
        Ok(())
    })
    .await?;
    rt.on(topics::GOAL, |p: &mut Planner, goal, _| {
        tracing::info!(goal_id = %goal.goal_id, "new goal");
        Ok(p.core.on_goal(&goal)?)
    })
    .await?;
    rt.on(topics::HUMAN_STATE, |p: &mut Planner, person, _| {
        Ok(p.core.on_person(&person)?)
    })
    .await?;
    rt.on(topics::ROBOT_STATE, |p: &mut Planner, robot, _| {
        Ok(p.core.on_robot(&robot)?)
    })
    .await?;
    rt.on(topics::LEASH_STATE, |p: &mut Planner, leash, ctx| {
        Ok(p.core.on_leash(&leash, ctx.now_s())?)
    })
    .await?;
    rt.on(topics::HUMAN_FORECAST, |p: &mut Planner, forecast, ctx| {
        Ok(p.core.on_forecast(&forecast, ctx.now_s())?)
    })
    .await?;
    rt.serve(topics::PLAN_SERVICE, |p: &mut Planner, request, _| {
        let mut answer = p.core.answer(request);
        answer.header = Some(p.reply_stamper.stamp());
        Ok(answer)
    })
    .await?;
    rt.every(period, move |p: &mut Planner, ctx| {
        let waypoints = p.core.waypoints(ctx.now_s());
        if let Some(e) = p.core.take_replan_error() {
            tracing::warn!("the person is off the path and no path starts where they are ({e}): the previous path is kept, tried again every {REPLAN_RETRY_S} s");
        }
        let mut status = p.core.guide_status();
        let now = (status.state(), status.recovery());
        if p.said != Some(now) {
            match now.0 {
                msgs::GuideState::Recovering => tracing::warn!(goal_id = %status.goal_id, remaining_m = status.remaining_m, "stalled, recovering: {}", status.detail),
                msgs::GuideState::Stopped => tracing::error!(goal_id = %status.goal_id, "{}", status.detail),
                state => tracing::info!(goal_id = %status.goal_id, "guide: {}", state.as_str_name()),
            }
            p.said = Some(now);
        }
        status.header = Some(p.status_stamper.stamp());
        ctx.put(&status_out, status);
        if let Some(w) = waypoints {
            let mut w = w?;
            w.header = Some(p.waypoint_stamper.stamp());
            ctx.put(&waypoints_out, w);
        }
        Ok(())
    });
    rt.after_inputs(move |p: &mut Planner, ctx| {
        if let Some(mut path) = p.core.take_path() {
            path.header = Some(p.path_stamper.stamp());
            tracing::info!(
                length_m = path.length_m,
                samples = path.samples.len(),
                "new path"
            );
            ctx.put(&path_out, path);
        }
        Ok(())
    });
    let planner = Planner {
        core: PlannerCore::new(settings),
        path_stamper: HeaderStamper::new(robot_id.clone(), "map"),
        waypoint_stamper: HeaderStamper::new(robot_id.clone(), "map"),
        status_stamper: HeaderStamper::new(robot_id.clone(), "map"),
        said: None,
        reply_stamper: HeaderStamper::new(robot_id, "map"),
    };
    rt.run(planner).await
}
