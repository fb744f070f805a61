"""``swimbench mpc``: one episode of the MPC controller (see :mod:`swimbench.optim.mpc`)."""

from __future__ import annotations


from swimbench.arguments import (UsageError, add_links_argument, add_problem_arguments,
                                 integer_in, output_file, print_json)
from swimbench.evaluation import run_episode
from swimbench.gaits import GaitPolicy, load_gait
from swimbench.optim.mpc import HORIZON, MAX_HORIZON, mpc_episode
from swimbench.model import make_swimmer
from swimbench.protocol import EPISODE_STEPS, LINKS


def add_parser(subparsers) -> None:
    """Register ``mpc``."""
    p = subparsers.add_parser(
        "mpc", help="play one episode of receding-horizon control (IPOPT on the nominal model)",
        description="Play one episode (or its first N steps) of the MPC controller: at every "
                    "step one IPOPT solve over the next H steps, with the reference gait's "
                    "value-to-go as terminal term. Prints the return and the median and worst "
                    "per-step solve time, and the reference gait's own return if --gait is given.")
    add_problem_arguments(p)
    add_links_argument(p, recorded=True)
    p.add_argument("--horizon", type=integer_in(1, MAX_HORIZON), default=HORIZON, metavar="H",
                   help=f"steps per plan, 1 to {MAX_HORIZON} (default: {HORIZON})")
    p.add_argument("--max-episode-steps", "--steps", dest="steps",
                   type=integer_in(1, EPISODE_STEPS), metavar="N",
                   help=f"play only the first N steps, 1 to {EPISODE_STEPS} (default: all; "
                        f"--steps, the old spelling, still works for one release: elsewhere "
                        f"--steps counts training steps)")
    p.add_argument("--gait", metavar="FILE",
                   help="reference gait JSON, e.g. results/optimise/fourier-low-distance-h3.json "
                        "(default: BFG; for N links its serpenoid); its joints give the link "
                        "count")
    p.add_argument("--json", nargs="?", const="-", metavar="FILE",
                   help="write the result as JSON to FILE (or stdout without FILE)")
    p.set_defaults(func=cmd_mpc)


def cmd_mpc(args) -> int:
    if args.json not in (None, "-"):
        output_file(args.json, "--json")
    gait, links = None, args.links
    if args.gait is not None:
        try:  # checked against the start of the swimmer of its own joints' link count
            gait = load_gait(args.gait)
        except ValueError as err:
            raise UsageError(f"--gait {err}" if str(args.gait) in str(err)
                             else f"--gait {args.gait}: {err}") from None
        own = gait.n_joints + 1
        if links is not None and links != own:
            raise UsageError(f"--gait {args.gait} is for a {own}-link swimmer (its joints say so), "
                             f"not {links} links; leave out --links, or name {own}")
        links = own
    links = LINKS if links is None else links
    swimmer = args.swimmer if links == LINKS else make_swimmer(args.swimmer, n_links=links)
    result = mpc_episode(swimmer, args.task, args.horizon, gait, steps=args.steps)
    record = {"method": "mpc", "swimmer": args.swimmer, "task": args.task,
              **({"links": links} if links != LINKS else {}), "gait_file": args.gait, **result}
    if gait is not None:
        kwargs = {} if args.steps is None else {"max_steps": args.steps}
        record["gait_return"] = run_episode(GaitPolicy(gait), swimmer, args.task,
                                            **kwargs)["return"]
    if args.json is None:
        body = "" if links == LINKS else f", {links} links"
        line = (f"MPC (H = {result['horizon']}, reference {result['gait']}) on {args.swimmer} Re{body}, "
                f"{args.task} task, {result['steps']} steps: return {result['return']:.4f}, "
                f"distance {result['distance_m']:.6g} m, energy penalty {result['penalty']:.4f}; "
                f"solve per step: median {1e3 * result['median_s']:.1f} ms, worst "
                f"{1e3 * result['worst_s']:.1f} ms (CPU {1e3 * result['cpu_median_s']:.1f} / "
                f"{1e3 * result['cpu_worst_s']:.1f} ms)")
        if result["capped_steps"]:
            line += f"; {result['capped_steps']} step(s) stopped at IPOPT's iteration cap"
        print(line)
        if gait is not None:
            print(f"reference gait {gait.name} played open loop: return {record['gait_return']:.4f}")
    else:
        print_json(record, args.json)
    return 0
