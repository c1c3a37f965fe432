"""Worker commands: `worker [--ray auto|ADDRESS]`, `jobs [cancel ID | deploy --env NAME |
settings [--set K=V]]`, `report --env NAME`."""
from __future__ import annotations

import argparse

from app.commands.options import add_device_option
from storage.results import MODES


def register(subparsers, common: argparse.ArgumentParser) -> None:
    worker = subparsers.add_parser("worker", parents=[common],
                                   help="run a background worker (training, evaluation, pre-labels)")
    worker.add_argument("--threads", type=int, default=None, metavar="N",
                        help="torch threads for training (default: all cores but one, for the UI); "
                             "with --ray, the CPUs each Ray task asks for (default 1)")
    add_device_option(worker)
    worker.add_argument("--ray", default=None, metavar="auto|ADDRESS",
                        help="run evaluations and fine-tunings as tasks on this Ray cluster "
                             "(auto: the one `ray start --head` started here; else HOST:PORT)")
    worker.add_argument("--until-idle", action="store_true",
                        help="exit once no job is queued or running (for scripts)")
    worker.set_defaults(func=worker_command)

    jobs = subparsers.add_parser("jobs", parents=[common], help="list jobs with state and progress")
    jobs.add_argument("--last", type=int, default=30, metavar="N", help="finished jobs to show (30)")
    jobs.set_defaults(func=jobs_command)
    actions = jobs.add_subparsers(dest="jobs_command", required=False, parser_class=type(jobs))
    cancel = actions.add_parser("cancel", parents=[common], help="cancel a queued or running job")
    cancel.add_argument("id", type=int, metavar="ID")
    cancel.set_defaults(func=cancel_command)
    deploy = actions.add_parser("deploy", parents=[common],
                                help="queue QD100: fine-tune on all four quarters (the model to deploy)")
    deploy.add_argument("--env", required=True, metavar="NAME")
    deploy.set_defaults(func=deploy_command)
    settings = actions.add_parser("settings", parents=[common],
                                  help="show or change the workers' settings (kept in the data directory)")
    settings.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                          help='e.g. --set debounce_s=10 --set qualified_recipe=\'{"epochs": 20}\' '
                               "(VALUE is JSON, or a plain string)")
    settings.set_defaults(func=settings_command)

    report = subparsers.add_parser("report", parents=[common],
                                   help="the qualification table and plots of an environment")
    report.add_argument("--env", required=True, metavar="NAME")
    report.add_argument("--mode", default="paper", choices=list(MODES))
    report.add_argument("--out", metavar="DIR", help="where report.json and the PNGs go "
                                                     "(default: DATA/reports/<id>-<env>/)")
    report.set_defaults(func=report_command)


def _store(args):
    from storage import Store

    return Store.open(args.data)


def worker_command(args) -> int:
    import logging

    from app.errors import UsageError
    from app.worker.run import run_worker

    if args.threads is not None and args.threads < 1:
        raise UsageError(f"--threads must be at least 1, got {args.threads}")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    run_worker(args.data, threads=args.threads, exit_when_idle=args.until_idle, ray_address=args.ray,
               device=args.device)
    return 0


def jobs_command(args) -> None:
    from app.cli import emit
    from app.errors import UsageError
    from storage.queue import JobQueue

    if args.last < 0:
        raise UsageError(f"--last must be 0 or more, got {args.last}")
    with _store(args) as store:
        every = JobQueue(store).jobs()
    live = [j for j in every if j.state in ("queued", "running")]
    finished = [j for j in every if j.state not in ("queued", "running")][-args.last:] if args.last else []
    shown = sorted(live + finished, key=lambda j: j.id)
    emit(args, {"jobs": [j.to_dict() for j in shown]}, format_jobs(shown))


def format_jobs(jobs) -> str:
    if not jobs:
        return "no jobs yet (label the test quarter of an environment; a worker queues them)"
    from storage.clock import utc

    now = utc()
    lines = [f"{'id':>4}  {'kind':<8}  {'state':<9}  {'progress':>8}  {'epoch':>7}  {'loss':>7}  "
             f"{'eta':>6}  {'try':>3}  what"]
    for job in jobs:
        epoch = f"{job.epoch}/{job.epochs}" if job.epoch is not None and job.epochs else ""
        loss = f"{job.loss:.3f}" if job.loss is not None else ""
        eta = f"{job.eta_s:.0f}s" if job.eta_s and job.state == "running" else ""
        what = (job.key or "") + (" (stale)" if job.stale else "")
        if job.state == "queued" and job.run_after and job.run_after > now:
            what += f"  starts after {job.run_after[11:19]} UTC (waiting for label edits to settle)"
        if job.error:
            what += f"  error: {job.error[:100]}"
        lines.append(f"{job.id:>4}  {job.kind:<8}  {job.state:<9}  {100 * job.progress:>7.0f}%  {epoch:>7}  "
                     f"{loss:>7}  {eta:>6}  {job.attempts:>3}  {what}")
    return "\n".join(lines)


def cancel_command(args) -> None:
    from app.cli import emit
    from storage.queue import JobQueue

    with _store(args) as store:
        job = JobQueue(store).cancel(args.id)
    emit(args, job.to_dict(), f"cancelled job {job.id} ({job.kind}); a running one stops at its next step")


def deploy_command(args) -> None:
    from app.cli import emit
    from app.worker.settings import WorkerSettings
    from app.worker.triggers import Triggers
    from storage.queue import JobQueue

    with _store(args) as store:
        env = store.environment(args.env)
        job = Triggers(store, JobQueue(store), WorkerSettings.load(store)).request_deploy(env.id)
    emit(args, job.to_dict(), f"job {job.id} ({job.kind}, {job.state}): QD100 for {env.name} on all four "
                              "quarters; it has no honest test set of its own")


def settings_command(args) -> None:
    import json

    from app.cli import emit
    from app.errors import UsageError
    from app.worker.settings import WorkerSettings

    with _store(args) as store:
        current = WorkerSettings.load(store).to_dict()
        for item in args.set:
            key, sep, text = item.partition("=")
            if not sep or not key:
                raise UsageError(f"--set takes KEY=VALUE, got {item!r}")
            try:
                current[key.strip()] = json.loads(text)
            except json.JSONDecodeError:
                current[key.strip()] = text
        settings = WorkerSettings.from_dict(current)
        if args.set:
            _check_recipe(settings)
            settings.save(store)
    document = settings.to_dict()
    emit(args, document, "\n".join(f"{k} = {json.dumps(v)}" for k, v in document.items()))


def _check_recipe(settings) -> None:
    """Refuse recipe overrides the qualified recipe does not have (before any job trips on them)."""
    from models.recipes import Recipe, qualified_recipe

    Recipe.from_dict({**qualified_recipe("small").to_dict(), **settings.qualified_recipe})


def report_command(args) -> None:
    from app.cli import emit
    from app.report import build_report, format_report, write_report

    with _store(args) as store:
        env = store.environment(args.env)
        document = build_report(store, env, mode=args.mode)
        paths = write_report(store, env, document, args.out)
    document["files"] = [str(p) for p in paths]
    emit(args, document, format_report(document) + "\nwrote " + ", ".join(str(p) for p in paths))
