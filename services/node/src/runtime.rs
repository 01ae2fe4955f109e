//! The one event loop every service runs: inputs (bus topics, queries, timers, channels) in, handlers run
//! one at a time on the service's core, outputs published in the order the handlers queued them.
//!
//! A service declares its inputs on a [`Runtime`], each with a handler `FnMut(&mut C, message, &mut
//! Ctx<C>)`, and calls [`Runtime::run`] with its core. Each input is received by a task of its own and
//! handed to the loop, so the core is never shared and needs no lock. After every batch of inputs (all
//! that are waiting, newest last) the loop runs the service's [`Runtime::after_inputs`] step, then
//! publishes what the handlers queued, then runs what they deferred with [`Ctx::then`]. A handler's
//! error is logged and the service goes on; an input that closes ends the service with an error.
//! The queue into the loop is bounded ([`EVENT_QUEUE`]): a core that falls behind makes its inputs
//! wait, each in its own task and then in the bus's own bounded queue, instead of a queue growing
//! without end; a timer's tick that finds the queue full is skipped, as one missed while busy is.
//! Ctrl-C or SIGTERM ends it cleanly: the liveliness token is withdrawn and the session closed.

use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::time::{Duration, Instant};

use bvip_bus::{Bus, Publisher, Request, Service, Topic};
use bvip_msgs::BusMessage;
use tokio::sync::mpsc;
use tokio::task::JoinSet;

use crate::{Node, NodeStatus, shutdown_signal};

type Io = Pin<Box<dyn Future<Output = anyhow::Result<()>> + Send>>;
type Handler<C> = Box<dyn FnOnce(&mut C, &mut Ctx<C>) -> anyhow::Result<()> + Send>;
type Step<C> = Box<dyn FnMut(&mut C, &mut Ctx<C>) -> anyhow::Result<()> + Send>;
type Wake<C> = Box<dyn Fn(&C) -> Option<f64> + Send>;

/// How many inputs and ticks may wait for the core: at the loop's rates (a few hundred messages a
/// second at most) a second's worth and more, so only a core stalled for that long fills it.
pub const EVENT_QUEUE: usize = 1024;

enum Event<C> {
    Input(Handler<C>),
    Tick(usize),
}

/// Hands `work` on the core to the loop, waiting while its queue is full; false once the loop has
/// stopped listening.
async fn hand<C>(
    tx: &mpsc::Sender<Event<C>>,
    work: impl FnOnce(&mut C, &mut Ctx<C>) -> anyhow::Result<()> + Send + 'static,
) -> bool {
    tx.send(Event::Input(Box::new(work))).await.is_ok()
}

/// A typed output of a service: a topic it publishes, shared by the handlers that queue messages on it.
pub struct Output<M>(Arc<Publisher<M>>);

impl<M> Clone for Output<M> {
    fn clone(&self) -> Self {
        Self(self.0.clone())
    }
}

impl<M: BusMessage> Output<M> {
    /// Publishes `message` at once, outside any handler (before the loop starts, say).
    pub async fn publish_now(&self, message: &M) -> anyhow::Result<()> {
        self.0
            .put(message)
            .await
            .map_err(|e| anyhow::anyhow!("publish on {}: {e}", self.0.key()))
    }
}

/// What a handler may do besides changing the core: read the service's clock, queue publications and
/// replies (sent once the handler returns, in order), and defer work until they are out.
pub struct Ctx<C> {
    epoch: Instant,
    io: Vec<Io>,
    then: Vec<Handler<C>>,
    status: NodeStatus,
}

impl<C> Ctx<C> {
    /// Seconds since the service started, on the monotonic clock: the time cores are given.
    pub fn now_s(&self) -> f64 {
        self.epoch.elapsed().as_secs_f64()
    }

    /// Queues `message` on `output`.
    pub fn put<M: BusMessage + Send + Sync + 'static>(&mut self, output: &Output<M>, message: M) {
        let output = output.clone();
        self.io
            .push(Box::pin(async move { output.publish_now(&message).await }));
    }

    /// Runs `work` on the core once this batch's publications are out (the MPC's preparation of the
    /// next period, say, which must not delay the commands).
    pub fn then(
        &mut self,
        work: impl FnOnce(&mut C, &mut Ctx<C>) -> anyhow::Result<()> + Send + 'static,
    ) {
        self.then.push(Box::new(work));
    }

    /// The status the heartbeat reports.
    pub fn status(&self) -> &NodeStatus {
        &self.status
    }

    fn reply<Req, Rep>(&mut self, request: Request<Req, Rep>, answer: Result<Rep, String>)
    where
        Req: Send + 'static,
        Rep: BusMessage + Send + Sync + 'static,
    {
        self.io.push(Box::pin(async move {
            let sent = match answer {
                Ok(reply) => request.reply(&reply).await,
                Err(text) => request.reply_error(&text).await,
            };
            sent.map_err(|e| anyhow::anyhow!("reply: {e}"))
        }));
    }
}

/// A service's inputs, timers and step, run on its core by [`Runtime::run`].
pub struct Runtime<C> {
    node: Node,
    epoch: Instant,
    tx: mpsc::Sender<Event<C>>,
    rx: mpsc::Receiver<Event<C>>,
    inputs: JoinSet<anyhow::Result<()>>,
    ticks: Vec<Step<C>>,
    after_inputs: Option<Step<C>>,
    wake: Option<Wake<C>>,
}

impl<C: Send + 'static> Runtime<C> {
    /// A runtime on the bus of `node`.
    pub fn new(node: Node) -> Self {
        let (tx, rx) = mpsc::channel(EVENT_QUEUE);
        Self {
            node,
            epoch: Instant::now(),
            tx,
            rx,
            inputs: JoinSet::new(),
            ticks: Vec::new(),
            after_inputs: None,
            wake: None,
        }
    }

    /// The bus.
    pub fn bus(&self) -> &Arc<Bus> {
        self.node.bus()
    }

    /// The status the heartbeat reports.
    pub fn status(&self) -> &NodeStatus {
        self.node.status()
    }

    /// Seconds since the service started (the clock [`Ctx::now_s`] reads).
    pub fn now_s(&self) -> f64 {
        self.epoch.elapsed().as_secs_f64()
    }

    /// An output on `topic`.
    pub async fn output<M: BusMessage>(&self, topic: Topic<M>) -> anyhow::Result<Output<M>> {
        Ok(Output(Arc::new(self.bus().publisher(topic).await?)))
    }

    /// Every message on `topic` goes to `handler`.
    pub async fn on<M, F>(&mut self, topic: Topic<M>, handler: F) -> anyhow::Result<()>
    where
        M: BusMessage + Send + 'static,
        F: Fn(&mut C, M, &mut Ctx<C>) -> anyhow::Result<()> + Send + Sync + 'static,
    {
        let subscriber = self.bus().subscriber(topic).await?;
        let handler = Arc::new(handler);
        let tx = self.tx.clone();
        self.inputs.spawn(async move {
            loop {
                let message = subscriber.recv().await?.message;
                let handler = handler.clone();
                if !hand(&tx, move |core, ctx| handler(core, message, ctx)).await {
                    return Ok(());
                }
            }
        });
        Ok(())
    }

    /// Every message on `topic` goes to `forward` at once, in its input's own task and without the core:
    /// for a service that hands its inputs to a thread of its own (the gateway's control loop), so that
    /// they wait for nothing the loop does (its publications). An error ends the service: it means the
    /// inputs have nowhere left to go.
    pub async fn forward<M, F>(&mut self, topic: Topic<M>, forward: F) -> anyhow::Result<()>
    where
        M: BusMessage + Send + 'static,
        F: Fn(M) -> anyhow::Result<()> + Send + Sync + 'static,
    {
        let subscriber = self.bus().subscriber(topic).await?;
        self.inputs.spawn(async move {
            loop {
                forward(subscriber.recv().await?.message)?;
            }
        });
        Ok(())
    }

    /// Every query on `service` is answered by `handler`: a reply, or an error text sent to the asker.
    pub async fn serve<Req, Rep, F>(
        &mut self,
        service: Service<Req, Rep>,
        handler: F,
    ) -> anyhow::Result<()>
    where
        Req: BusMessage + Send + 'static,
        Rep: BusMessage + Send + Sync + 'static,
        F: Fn(&mut C, &Req, &mut Ctx<C>) -> Result<Rep, String> + Send + Sync + 'static,
    {
        let queryable = self.bus().queryable(service).await?;
        let handler = Arc::new(handler);
        let tx = self.tx.clone();
        self.inputs.spawn(async move {
            loop {
                let request = queryable.recv().await?;
                let handler = handler.clone();
                let answered = hand(&tx, move |core, ctx| {
                    let answer = handler(core, &request.message, ctx);
                    ctx.reply(request, answer);
                    Ok(())
                })
                .await;
                if !answered {
                    return Ok(());
                }
            }
        });
        Ok(())
    }

    /// The occupancy map, however it comes: the `srv/map` query a late joiner repeats until the mapping
    /// service answers, then every update on `map`. One way for every service that needs the map.
    pub async fn on_map<F>(&mut self, handler: F) -> anyhow::Result<()>
    where
        F: Fn(&mut C, bvip_msgs::OccupancyGrid, &mut Ctx<C>) -> anyhow::Result<()>
            + Send
            + Sync
            + 'static,
    {
        let handler = Arc::new(handler);
        let on_topic = handler.clone();
        self.on(bvip_bus::topics::MAP, move |core, map, ctx| {
            on_topic(core, map, ctx)
        })
        .await?;
        let (bus, tx) = (self.bus().clone(), self.tx.clone());
        self.inputs.spawn(async move {
            let map = crate::fetch_map(bus).await?;
            hand(&tx, move |core, ctx| handler(core, map, ctx)).await;
            Ok(())
        });
        Ok(())
    }

    /// Every item of `channel` (a thread's output, say) goes to `handler`. The channel is bounded: a
    /// sender that outpaces the core finds it full and decides what to drop.
    pub fn on_channel<T, F>(&mut self, mut channel: mpsc::Receiver<T>, handler: F)
    where
        T: Send + 'static,
        F: Fn(&mut C, T, &mut Ctx<C>) -> anyhow::Result<()> + Send + Sync + 'static,
    {
        let handler = Arc::new(handler);
        let tx = self.tx.clone();
        self.inputs.spawn(async move {
            while let Some(item) = channel.recv().await {
                let handler = handler.clone();
                if !hand(&tx, move |core, ctx| handler(core, item, ctx)).await {
                    return Ok(());
                }
            }
            anyhow::bail!("its input channel closed")
        });
    }

    /// `step` every `period`; a tick missed while the core was busy is skipped, not made up.
    pub fn every(
        &mut self,
        period: Duration,
        step: impl FnMut(&mut C, &mut Ctx<C>) -> anyhow::Result<()> + Send + 'static,
    ) {
        let index = self.ticks.len();
        self.ticks.push(Box::new(step));
        let tx = self.tx.clone();
        self.inputs.spawn(async move {
            let mut tick = tokio::time::interval(period);
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
            loop {
                tick.tick().await;
                match tx.try_send(Event::Tick(index)) {
                    Ok(()) | Err(mpsc::error::TrySendError::Full(_)) => {}
                    Err(mpsc::error::TrySendError::Closed(_)) => return Ok(()),
                }
            }
        });
    }

    /// `step` after every batch of inputs (and at the core's wake-up time, see [`Runtime::wake_at`]):
    /// where a service whose work is due on its inputs, not on a clock, does it.
    pub fn after_inputs(
        &mut self,
        step: impl FnMut(&mut C, &mut Ctx<C>) -> anyhow::Result<()> + Send + 'static,
    ) {
        self.after_inputs = Some(Box::new(step));
    }

    /// The latest time the loop wakes up without an input, s on the service's clock (None: no such
    /// time): a deadline the core keeps, after which [`Runtime::after_inputs`] runs anyway.
    pub fn wake_at(&mut self, deadline_s: impl Fn(&C) -> Option<f64> + Send + 'static) {
        self.wake = Some(Box::new(deadline_s));
    }

    /// Runs the loop on `core` until Ctrl-C or SIGTERM, or until an input fails; then leaves the bus.
    pub async fn run(mut self, mut core: C) -> anyhow::Result<()> {
        let service = self.node.service;
        let result = tokio::select! {
            r = self.serve_loop(&mut core) => r,
            _ = shutdown_signal() => {
                tracing::info!(service, "shutting down");
                Ok(())
            }
        };
        self.inputs.abort_all();
        self.node.stop().await?;
        result
    }

    async fn serve_loop(&mut self, core: &mut C) -> anyhow::Result<()> {
        let service = self.node.service;
        let mut ctx = Ctx {
            epoch: self.epoch,
            io: Vec::new(),
            then: Vec::new(),
            status: self.node.status().clone(),
        };
        loop {
            let deadline = self.wake.as_ref().and_then(|w| w(core)).map(|s| {
                tokio::time::Instant::from_std(self.epoch) + Duration::from_secs_f64(s.max(0.0))
            });
            let first = tokio::select! {
                e = self.rx.recv() => e,
                Some(r) = self.inputs.join_next() => {
                    // An input task ended: the map fetch when done, anything else because it failed.
                    match r {
                        Ok(Ok(())) => continue,
                        Ok(Err(e)) => return Err(e.context(format!("{service}: an input failed"))),
                        Err(e) => anyhow::bail!("{service}: an input task: {e}"),
                    }
                }
                _ = sleep_until(deadline) => None,
            };
            // One batch: the event that woke the loop and every one already waiting, in order.
            let mut next = first;
            while let Some(event) = next {
                let outcome = match event {
                    Event::Input(handler) => busy(|| handler(core, &mut ctx)),
                    Event::Tick(i) => busy(|| (self.ticks[i])(core, &mut ctx)),
                };
                if let Err(e) = outcome {
                    tracing::warn!(error = %e, "{service}");
                }
                next = self.rx.try_recv().ok();
            }
            if let Some(step) = self.after_inputs.as_mut()
                && let Err(e) = busy(|| step(core, &mut ctx))
            {
                tracing::warn!(error = %e, "{service}");
            }
            // Out in order, then what was deferred until they were (which may queue more).
            while !ctx.io.is_empty() || !ctx.then.is_empty() {
                for io in std::mem::take(&mut ctx.io) {
                    if let Err(e) = io.await {
                        tracing::warn!(error = %e, "{service}");
                    }
                }
                for work in std::mem::take(&mut ctx.then) {
                    if let Err(e) = busy(|| work(core, &mut ctx)) {
                        tracing::warn!(error = %e, "{service}");
                    }
                }
            }
        }
    }
}

async fn sleep_until(deadline: Option<tokio::time::Instant>) {
    match deadline {
        Some(d) => tokio::time::sleep_until(d).await,
        None => std::future::pending().await,
    }
}

/// Runs `work` telling tokio this worker is busy: a model rollout or a solve takes milliseconds.
fn busy<T>(work: impl FnOnce() -> T) -> T {
    tokio::task::block_in_place(work)
}
