"""Command `phrii-indentation BAG -o MAP.yaml`: a recorded session into a stiffness map."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from phrii_sim_node.io.interrupt import tool_main
from phrii_sim_node.io.outdir import files_together

from phrii_indentation.analysis import Result, analyse
from phrii_indentation.bag_io import read_bag
from phrii_indentation.errors import AnalysisError, BagError, ConfigError, DataError
from phrii_indentation.params import PARAMS, Value, config_from, describe
from phrii_indentation.stiffness_map import check_output, write_map

PROG = 'phrii-indentation'


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
        description='Turn a recorded indentation session (rosbag2, mcap or sqlite3; Phantom '
        'pose + Nano17 wrench) into a dorsum stiffness map (YAML, SI units).',
    )
    p.add_argument('bag', type=Path, help='bag directory, or a .mcap / .db3 file')
    p.add_argument('-o', '--output', type=Path, required=True, help='map file to write (YAML)')
    p.add_argument('--plot', type=Path, help='also save a figure (png, pdf, svg)')
    p.add_argument('-q', '--quiet', action='store_true', help='print nothing on success')
    for prm in PARAMS:
        flag = '--' + prm.name.replace('_', '-')
        if isinstance(prm.default, list):
            p.add_argument(
                flag,
                type=float,
                nargs=len(prm.default),
                metavar=('X', 'Y', 'Z'),
                help=describe(prm) + f'; default {prm.default}',
            )
        else:
            kind = type(prm.default)
            p.add_argument(
                flag,
                type=kind,
                choices=prm.choices or None,
                help=describe(prm) + f'; default {prm.default}',
            )
    return p


def report(result: Result) -> str:
    """Human-readable summary, in N/mm."""
    lines = [f'{"id":>3} {"region":<16} {"k_dorsum [N/mm]":>18} {"n":>3}']
    for p in result.points:
        k = f'{p.k_mean * 1e-3:.3f} ± {p.k_std * 1e-3:.3f}'
        lines.append(f'{p.id:>3} {p.region:<16} {k:>18} {p.n:>3}')
    s = result.summary['k_dorsum_n_per_m']
    assert isinstance(s, dict)
    lines.append(
        f'overall {s["mean"] * 1e-3:.3f} ± {s["std"] * 1e-3:.3f} N/mm over {s["n_points"]} points '
        f'(range {s["min"] * 1e-3:.2f} to {s["max"] * 1e-3:.2f})'
    )
    regions = result.summary['by_region']
    assert isinstance(regions, dict)
    for r, rs in regions.items():
        lines.append(f'  {r}: {rs["mean"] * 1e-3:.3f} ± {rs["std"] * 1e-3:.3f} N/mm')
    rejected = [c for c in result.cycles if c.reason is not None]
    lines.append(f'{len(result.cycles) - len(rejected)} cycles used, {len(rejected)} rejected')
    lines += [f'  rejected at t = {c.t_start:.2f} s: {c.reason}' for c in rejected]
    return '\n'.join(lines)


@tool_main(PROG)
def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    values: dict[str, Value] = {
        p.name: getattr(args, p.name) for p in PARAMS if getattr(args, p.name) is not None
    }
    try:
        cfg = config_from(values)
        for out in (args.output, args.plot):  # before the analysis, not after it
            if out:
                check_output(out)
        streams = read_bag(
            args.bag,
            str(values.get('pose_topic', PARAMS[0].default)),
            str(values.get('wrench_topic', PARAMS[1].default)),
        )
        result = analyse(streams, cfg)
        # the map and its figure appear together, or neither (an earlier pair kept)
        outs = [args.output, *([args.plot] if args.plot else [])]
        with files_together(outs[::-1]) as staged:
            if args.plot:
                from phrii_indentation.plots import plot_result

                plot_result(result, staged[0])
            write_map(result, staged[-1])
    except (BagError, DataError, AnalysisError, ConfigError, OSError) as err:
        print(f'{PROG}: error: {err}', file=sys.stderr)
        return 1
    if not args.quiet:
        print(report(result))
        print(f'wrote {args.output}' + (f' and {args.plot}' if args.plot else ''))
    return 0


if __name__ == '__main__':
    sys.exit(main())
