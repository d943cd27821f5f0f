"""``inpipe export-fmu``: the plant as an FMI 2.0 co-simulation FMU (docs/fmu.md)."""

from __future__ import annotations

import argparse
from typing import Any

from dbc import load_codec
from hil.cli.options import add_scenario_options, output_path, scenario_from_args
from hil.fmu.export import PlantSetup, export_fmu
from hil.outputs import check_writable
from hil.wiring import control_period_s


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "export-fmu", help="write the plant as an FMI 2.0 co-simulation FMU",
        description="Write the plant (network, orientation, differential, parameters, noise "
                    "seed) as an FMI 2.0 co-simulation FMU for FMPy, OpenModelica, "
                    "Simulink and other FMI masters. The FMU runs the installed inpipe's "
                    "plant inside the importing tool's Python (docs/fmu.md).")
    add_scenario_options(parser)
    parser.add_argument("-o", "--output", type=output_path, required=True,
                        metavar="FILE.fmu", help="the FMU to write")
    parser.set_defaults(func=_do_export_fmu)


def _do_export_fmu(args: argparse.Namespace) -> int:
    check_writable(args.output, "FMU")
    scenario = scenario_from_args(args)
    setup = PlantSetup(network=scenario.network, params=scenario.params,
                       orientation_deg=scenario.orientation_deg,
                       differential=scenario.differential, seed=scenario.seed,
                       control_period_s=control_period_s(load_codec()))
    out = export_fmu(setup, args.output)
    print(f"inpipe export-fmu: wrote {out} ({out.stat().st_size} bytes)")
    return 0
