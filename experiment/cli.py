"""``experiment``: run observers through the yes/no trials of Section 6 in a PsychoPy window.

  experiment run --config config/experiment.toml --participant P01 --session 1 [--resume]
  experiment simulate --config config/experiment.toml --participants 11 --model weibull
  experiment check --config config/experiment.toml [--participant P01 --session 1]

User errors (a bad config, manifest, participant id, a missing image, an
existing session) print one message and exit with status 2; nothing is written.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from stimuli.cliutil import add_config, add_verbosity, run_command, setup_logging_from
from stimuli.configfile import ConfigError

from experiment.config import DEFAULT_EXPERIMENT_CONFIG, load_experiment_config
from experiment.run import (SessionError, check_demographics, check_images, check_stimuli, plan_session,
                            run_session, simulate_sessions)
from experiment.schedule import schedule_for
from experiment.simulate import MODELS


def _session_number(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a session number, got {text!r}") from None


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="experiment", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="Run 'experiment COMMAND --help' for the options of a command.")
    add_verbosity(ap)
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", required=True)

    def common(p):
        add_config(p, default=str(DEFAULT_EXPERIMENT_CONFIG), help="experiment TOML (default: config/experiment.toml)")
        add_verbosity(p, sub=True)

    r = sub.add_parser("run", help="run (or resume) one session with an observer",
                       description="Run one session: instructions, then every trial of the session "
                                   "(pair side by side, yes/no keys, timeout, pause), one fsynced row "
                                   "per trial in results/{participant}_{expName}_{date}.csv. "
                                   "A start dialog asks for what the options did not give (participant, "
                                   "session; optionally age, sex and vision); --no-gui never shows it.")
    common(r)
    r.add_argument("--participant", metavar="ID", help="participant id: letters, digits, '-', '_'")
    r.add_argument("--session", metavar="N", type=_session_number, help="session number, 1-based")
    r.add_argument("--resume", action="store_true",
                   help="continue an interrupted session with exactly its unanswered trials")
    r.add_argument("--no-gui", action="store_true",
                   help="no start dialog (then --participant and --session are required)")
    r.add_argument("--age", help="optional: age in years")
    r.add_argument("--sex", choices=["female", "male", "other"], help="optional")
    r.add_argument("--vision", choices=["normal", "corrected"], help="optional")
    r.add_argument("--screenshots", metavar="DIR",
                   help="also save a PNG of every trial screen here (to check the setup)")

    s = sub.add_parser("simulate", help="write session files of simulated observers",
                       description="Simulated observers answer every session of the schedule from known "
                                   "psychometric functions ([simulate] in the config) and write files in "
                                   "exactly the format of real sessions (observer = simulated:MODEL).")
    common(s)
    s.add_argument("--participants", type=int, metavar="N", help="number of observers (default: config)")
    s.add_argument("--model", choices=MODELS, help="observer model (default: config)")
    s.add_argument("--seed", type=int, help="random seed (default: config)")
    s.add_argument("--out", metavar="DIR", help="output folder (default: simulate.out_dir)")
    s.add_argument("--prefix", help="participant ids are PREFIX01, PREFIX02, ... (default: config)")

    c = sub.add_parser("check", help="check the config, the manifest and the images without a window",
                       description="Validate the config and the manifest and check that every image "
                                   "exists and decodes at its size (the check a session does before "
                                   "its first trial); with --participant and --session, also the "
                                   "state of that session.")
    common(c)
    c.add_argument("--participant", metavar="ID")
    c.add_argument("--session", metavar="N", type=_session_number)
    return ap


def _run(args) -> int:

    cfg = load_experiment_config(args.config)
    participant, session = args.participant, args.session
    demo = dict(age=args.age, sex=args.sex, vision=args.vision)
    # The dialog asks for what the command line did not give; with both given it has nothing
    # to ask that matters (age, sex and vision are optional: --age, --sex, --vision).
    if not args.no_gui and (participant is None or session is None):
        try:
            from experiment.window import start_dialog      # PsychoPy and Qt; needs a display
        except Exception as e:
            raise SessionError(f"cannot show the start dialog ({type(e).__name__}: {e}); give "
                               f"--participant and --session with --no-gui, or run on the lab display") from None
        got = start_dialog(dict(participant=participant, session=session, **demo),
                           cfg.experiment.sessions, f"{cfg.experiment.name}: start a session")
        if got is None:
            print("experiment: cancelled in the start dialog; nothing was run", file=sys.stderr)
            return 2
        participant, session = got["participant"], int(got["session"])
        demo = dict(age=got["age"], sex=got["sex"], vision=got["vision"])
    missing = [f"--{n}" for n, v in (("participant", participant), ("session", session)) if v in (None, "")]
    if missing:
        raise SessionError(f"{' and '.join(missing)} required with --no-gui")
    return run_session(cfg, participant, session, resume=args.resume,
                       demographics=check_demographics(**demo), screenshot_dir=args.screenshots)


def _simulate(args) -> int:

    cfg = load_experiment_config(args.config)
    sim = cfg.simulate
    n = args.participants if args.participants is not None else sim.participants
    if n < 1:
        raise ConfigError(f"--participants: expected at least 1, got {n}")
    prefix = args.prefix if args.prefix is not None else sim.prefix
    out = Path(args.out) if args.out else cfg.resolve(sim.out_dir)
    paths = simulate_sessions(cfg, n, args.model or sim.model,
                              args.seed if args.seed is not None else sim.seed, out, prefix)
    print(f"experiment: wrote {len(paths)} session files of {n} simulated observers to {out}")
    return 0


def _check(args) -> int:

    cfg = load_experiment_config(args.config)
    if args.participant is not None or args.session is not None:
        if args.participant is None or args.session is None:
            raise ConfigError("check: give both --participant and --session, or neither")
        # As --resume would see it, changing nothing (a torn last line stays until the resume moves it).
        plan = plan_session(cfg, args.participant, args.session, resume=True, dry_run=True)
        check_images(plan)
        print(f"experiment: {args.participant} session {args.session}: {len(plan.trials)} trials, "
              f"{len(plan.todo)} not yet answered; its images are fine")
        return 0
    manifest, rows, trials = check_stimuli(cfg)
    e = cfg.experiment
    if e.design == "adaptive":                   # the schedule's length, not the stimuli's
        trials = schedule_for(rows, "check", 0, e)
    print(f"experiment: {manifest}: {len(rows)} stimuli, every image present at its size; "
          f"{e.design} design, {e.sessions} session(s) of about {len(trials) // e.sessions} trials")
    return 0


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging_from(args, "%(name)s: %(message)s")
    command = {"run": _run, "simulate": _simulate, "check": _check}[args.command]
    return run_command("experiment", lambda: command(args),
                       interrupted="interrupted; every answered trial is saved (continue with --resume)")


if __name__ == "__main__":
    sys.exit(main())
