//! `clickbait-edge toot-compare --data DIR --out OUT [--json]` (or one pair
//! of phases: `--train DIR --test DIR`, or `--seq DIR --split F`; with
//! none, the built-in scenarios rendered into `OUT/data` first): every
//! strategy on each scenario, `P_f` set to the lowest `P_max` among them
//! as in the paper, and the paper's Table I (clicks to `P_f`, mean ITB) as
//! `OUT/table.md` and `OUT/table.json`, with each strategy's `rounds.csv`
//! and model under `OUT/<scenario>/<strategy>/`, and the paper's figures:
//! `OUT/<scenario>-ctb.png`, `OUT/<scenario>-itb.png` and `OUT/p-max.png`.

use super::toot::{progress_bar, strategy_parser, PhaseArgs, Phases, RunArgs};
use anyhow::Context;
use clickbait_edge::scenario::ScenarioName;
use clickbait_edge::toot::compare::{compare, markdown};
use clickbait_edge::toot::{plot, Strategy};
use image::RgbImage;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// Arguments of `toot-compare`.
#[derive(clap::Args)]
pub struct Args {
    /// A folder holding both built-in scenarios as `clickbait-edge scenario
    /// --all --out DIR` writes them (`car-chaser-train`, `car-chaser-test`,
    /// ...). Without it and without phases: `OUT/data`, where the missing
    /// ones are rendered first.
    #[arg(long, conflicts_with_all = ["train", "seq"])]
    data: Option<PathBuf>,
    #[command(flatten)]
    phases: PhaseArgs,
    #[command(flatten)]
    run: RunArgs,
    /// The strategies to run, comma-separated; by default all but
    /// track+reacquire, which never fires on the built-in scenarios (add it
    /// to run it). The paper's (bbox, click, track) set `P_f` when any of
    /// them runs.
    #[arg(long, value_delimiter = ',', value_parser = strategy_parser(), default_values_t = Strategy::DEFAULT)]
    strategies: Vec<Strategy>,
    /// Benchmarks run at once; one per core by default (a round alternates
    /// between serial work and the parallel kernels, so one benchmark keeps
    /// about one core busy), each with an equal share of the cores for its
    /// kernels (unless `CANDLE_NUM_THREADS` sets candle's own).
    #[arg(long, default_value_t = std::thread::available_parallelism().map_or(1, |n| n.get()))]
    jobs: usize,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Print one JSON object (the table) instead of the Markdown table.
    #[arg(long)]
    json: bool,
}

/// The scenarios to compare on, by name.
fn scenarios(args: &Args) -> anyhow::Result<Vec<(String, Phases)>> {
    if !args.phases.is_empty() {
        return Ok(vec![(args.phases.name(), args.phases.open()?)]);
    }
    let data = match &args.data {
        Some(data) => data.clone(),
        None => {
            let data = args.out.join("data");
            super::scenario::ensure_builtin(&data)?;
            data
        }
    };
    ScenarioName::ALL
        .iter()
        .map(|name| {
            let name = name.as_str();
            let (train, test) = (
                data.join(format!("{name}-train")),
                data.join(format!("{name}-test")),
            );
            let phases = Phases::two((&train, None), (&test, None)).with_context(|| {
                format!(
                    "{name} (render it with `clickbait-edge scenario --all --out {}`)",
                    data.display()
                )
            })?;
            Ok((name.to_string(), phases))
        })
        .collect()
}

/// Runs every strategy on every scenario and writes the table.
pub fn run(args: Args) -> anyhow::Result<()> {
    share_cores(args.jobs);
    let scenarios = scenarios(&args)?;
    let models = args.run.models()?;
    let prepared = scenarios
        .iter()
        .map(|(_, phases)| args.run.prepare(phases, &models))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let rows: usize = prepared.iter().map(|(train, _)| train.frames.len() + 1).sum();
    let bar = progress_bar(rows * args.run.runs() * args.strategies.len())?;
    let began = std::time::Instant::now();
    let jobs: Vec<(usize, Strategy)> = (0..scenarios.len())
        .flat_map(|s| args.strategies.iter().map(move |&strategy| (s, strategy)))
        .collect();
    // A failed benchmark does not stop the others: the table holds every
    // one that finished, and the failures are reported at the end.
    let mut done = run_jobs(&jobs, args.jobs, |&(s, strategy)| {
        let outcome = args.run.benchmark(&models, &prepared[s], strategy, None, &bar)?;
        let out = args.out.join(&scenarios[s].0).join(strategy.name());
        args.run.write(&out, &models, &outcome)?;
        Ok(outcome)
    })
    .into_iter();
    let mut failures = Vec::new();
    let mut comparisons = Vec::new();
    for ((name, _), (_, test)) in scenarios.iter().zip(&prepared) {
        let mut outcomes = Vec::new();
        for (strategy, result) in args.strategies.iter().copied().zip(done.by_ref()) {
            match result {
                Ok(outcome) => outcomes.push((strategy, outcome)),
                Err(e) => failures.push(format!("{} on {name}: {e:#}", strategy.name())),
            }
        }
        if outcomes.is_empty() {
            continue;
        }
        let results: Vec<_> = outcomes
            .iter()
            .map(|(strategy, outcome)| (*strategy, args.run.runs(), &outcome.mean))
            .collect();
        let mut comparison = compare(name, models.coverage(test), &results)?;
        for (summary, (_, outcome)) in comparison.strategies.iter_mut().zip(&outcomes) {
            summary.engine = outcome.summary.engine;
        }
        comparisons.push(comparison);
        let series: Vec<_> = results
            .iter()
            .map(|&(strategy, _, mean)| (strategy, mean))
            .collect();
        save_png(
            &args.out.join(format!("{name}-ctb.png")),
            plot::ctb_over_frames(name, &series)?,
        )?;
        save_png(
            &args.out.join(format!("{name}-itb.png")),
            plot::itb_per_interaction(name, &series)?,
        )?;
    }
    bar.finish_and_clear();
    let failed = || {
        anyhow::anyhow!(
            "{} of {} benchmarks failed (the table in {} holds the others):\n{}",
            failures.len(),
            jobs.len(),
            args.out.display(),
            failures.join("\n")
        )
    };
    if comparisons.is_empty() {
        return Err(failed());
    }
    save_png(&args.out.join("p-max.png"), plot::p_max_bars(&comparisons)?)?;

    let table = markdown(&comparisons);
    let json = json!({ "eval_every": args.run.eval_every(), "scenarios": comparisons });
    for (file, text) in [
        ("table.md", table.clone()),
        ("table.json", serde_json::to_string_pretty(&json)? + "\n"),
    ] {
        let path = args.out.join(file);
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    eprintln!(
        "{} scenarios x {} strategies x {} runs, AP every {} frames: {:.0} s -> {}",
        comparisons.len(),
        args.strategies.len(),
        args.run.runs(),
        args.run.eval_every(),
        began.elapsed().as_secs_f64(),
        args.out.display()
    );
    if !failures.is_empty() {
        return Err(failed());
    }
    if args.json {
        super::print_json(&json)
    } else {
        print!("{table}");
        Ok(())
    }
}

/// Gives each of `jobs` benchmarks an equal share of the cores for
/// candle's own ops: candle's thread pool serves one caller at a time, so
/// benchmarks sharing it wait for each other; with one thread each, candle
/// runs each op on its caller's thread. An explicit setting is kept.
fn share_cores(jobs: usize) {
    const VAR: &str = "CANDLE_NUM_THREADS";
    if jobs > 1 && std::env::var_os(VAR).is_none() {
        // Called before any thread is started, so no other thread reads the
        // environment meanwhile.
        std::env::set_var(VAR, cores_per_job(jobs).to_string());
    }
}

/// Each of `jobs` benchmarks' share of the cores.
fn cores_per_job(jobs: usize) -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    (cores / jobs.max(1)).max(1)
}

/// `f` on every item, `workers` at a time, results in the items' order.
fn run_jobs<T: Sync, R: Send>(
    items: &[T],
    workers: usize,
    f: impl Fn(&T) -> anyhow::Result<R> + Sync,
) -> Vec<anyhow::Result<R>> {
    let next = AtomicUsize::new(0);
    let results: Vec<Mutex<Option<anyhow::Result<R>>>> = items.iter().map(|_| Mutex::new(None)).collect();
    let workers = workers.clamp(1, items.len().max(1));
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| {
                // Each worker's kernels on a pool of its own share of the
                // cores: on one shared pool, each job's products wait for the
                // other's. With two jobs on two cores, pools of one thread
                // each (and candle's ops inline) made the first minutes of
                // `--runs 5` 1.8x faster than one shared pool of two: 423
                // against 219-240 train frames a minute.
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(cores_per_job(workers))
                    .build();
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(item) = items.get(i) else { break };
                    let result = match &pool {
                        Ok(pool) => pool.install(|| f(item)),
                        Err(e) => Err(anyhow::anyhow!("starting a job's thread pool: {e}")),
                    };
                    *results[i].lock().expect("job result lock") = Some(result);
                }
            });
        }
    });
    results
        .into_iter()
        .map(|slot| {
            slot.into_inner()
                .expect("job result lock")
                .expect("every job ran")
        })
        .collect()
}

fn save_png(path: &Path, image: RgbImage) -> anyhow::Result<()> {
    image
        .save(path)
        .with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jobs_keep_their_order_run_on_their_share_of_the_cores_and_fail_alone() {
        let items: Vec<usize> = (0..5).collect();
        let seen: Vec<(usize, usize)> = run_jobs(&items, 2, |&i| Ok((i, rayon::current_num_threads())))
            .into_iter()
            .map(Result::unwrap)
            .collect();
        let share = cores_per_job(2);
        assert_eq!(seen, items.iter().map(|&i| (i, share)).collect::<Vec<_>>());

        let results = run_jobs(
            &items,
            2,
            |&i| if i == 1 { anyhow::bail!("job {i}") } else { Ok(i) },
        );
        let ok: Vec<usize> = results.iter().filter_map(|r| r.as_ref().ok().copied()).collect();
        assert_eq!(ok, [0, 2, 3, 4], "a failed job stops no other");
        assert_eq!(results[1].as_ref().unwrap_err().to_string(), "job 1");
    }
}
