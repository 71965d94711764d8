"""``identify plot FILE... --plot FILE.png``: time histories of attitude records."""

from __future__ import annotations

from identify._errors import UserError

HELP = "plot roll/pitch/yaw time histories of records [microrad]"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "plot",
        help=HELP,
        description="Time histories of roll, pitch and yaw [microrad], one panel per axis.",
    )
    p.add_argument("files", nargs="+", metavar="FILE", help="records (.csv or .npz)")
    p.add_argument("--plot", required=True, metavar="FILE.png", help="image to write")
    p.add_argument("--window", metavar="START:END", help="show only START <= t < END [s]")
    p.set_defaults(func=run)


def run(args) -> int:
    from identify.commands.psd import load_records
    from identify.plots import check_image_path, plot_time

    if not args.plot:
        raise UserError("--plot FILE.png is required")
    check_image_path(args.plot)
    records = load_records(args.files, args.window)
    out = plot_time(records, args.plot)
    print(f"wrote {out}")
    return 0
