"""``python tests/interrupt_probe.py ARGS``: the command line ``sbcontrol ARGS`` with a
progress bar that prints RUNNING (stdout) once the loop has recorded
``$SBCONTROL_PROBE_SAMPLES`` samples (default 200), so that a test or a benchmark can send
SIGINT to a loop that runs (tests/test_cli_interrupt.py, benchmarks/bench_cli.py)."""
import os
import sys

import sbcontrol.cli as cli

AT = int(os.environ.get("SBCONTROL_PROBE_SAMPLES", "200"))


def progress(total, label):
    class Bar:
        n = 0

        def update(self, n):
            Bar.n += n
            if Bar.n == AT:
                print("RUNNING", flush=True)

        def close(self):
            pass
    return Bar()


if __name__ == "__main__":
    cli.progress_bar = progress
    sys.argv = ["sbcontrol"] + sys.argv[1:]
    sys.exit(cli.main())
