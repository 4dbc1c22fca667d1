"""`star example c`: write the C example program (cpp/examples/pool_example.c, installed
as star/examples/) to a folder, with a pool's header (`star export --pool`) if asked."""

from __future__ import annotations

import argparse
from pathlib import Path

from star.cli.common import HelpFormatter
from star.paths import cpp_file

#: The examples by language: the files `star example LANG` writes (installed as
#: star/examples/ by CMakeLists.txt, or the source tree's cpp/examples/).
EXAMPLES = {"c": ("pool_example.c",)}
#: The header the C example includes.
C_HEADER = "star_pool.h"


def example_path(name: str) -> Path:
    """An example's file: installed (star/examples/), or the source tree's cpp/examples/."""
    return cpp_file("examples", name)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "example",
        help="write the C example program (one task on a microcontroller) to a folder",
        description="Write the example program to a folder: for c, pool_example.c, which "
        f"reads tasks (target, current joints), includes the pool header {C_HEADER} and "
        "prints the joints star.PoolPolicy(pool, 'int16').predict gives.",
        formatter_class=HelpFormatter,
    )
    p.add_argument("language", choices=sorted(EXAMPLES), help="the example's language")
    p.add_argument("-o", "--output", default=".", metavar="DIR", help="folder to write into")
    p.add_argument(
        "--pool",
        metavar="POOL",
        help=f"also write this pool's header (a name from star pools, or a folder) as {C_HEADER}, "
        "as star export --pool POOL does",
    )
    p.set_defaults(func=run_example_command)


def run_example_command(args: argparse.Namespace) -> int:
    from star.files import atomic_write_bytes, check_output_dir, check_output_file

    out = check_output_dir(args.output, "-o")
    sources = [example_path(name) for name in EXAMPLES[args.language]]
    header = out / C_HEADER
    for name in (*EXAMPLES[args.language], *([C_HEADER] if args.pool is not None else [])):
        check_output_file(out / name, "-o")  # before any work
    for src in sources:  # a copy the user has edited is theirs: never replaced
        mine = out / src.name
        if mine.is_file() and mine.read_bytes() != src.read_bytes():
            raise ValueError(
                f"-o {out}: {mine} exists and differs from STAR's {src.name} (edited?); "
                "STAR does not replace it: move it away or give another -o"
            )
    if args.pool is not None:  # `star export --pool POOL --header DIR/star_pool.h`
        from star.cli import export

        parser = argparse.ArgumentParser(prog="star")
        export.register(parser.add_subparsers())
        cmd = parser.parse_args(["export", "--pool", args.pool, "--header", str(header)])
        cmd.func(cmd)
    for src in sources:
        print(f"wrote {atomic_write_bytes(out / src.name, src.read_bytes(), '-o')}")
    print(f"build: cc -std=c99 -O2 {out / sources[0].name} -o pool_example -lm")
    if args.pool is None:
        print(f"  (it includes {header}: star export --pool NAME --header {header})")
    print("run:   ./pool_example x y z q_1 ... q_n   (target m, current joints rad; or stdin)")
    return 0
