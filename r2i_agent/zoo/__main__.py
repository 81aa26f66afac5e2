"""``python -m r2i_agent.zoo train|enjoy ARGS``: rl_zoo3's own entry points, R2I registered.

``ARGS`` are the zoo's (``--algo r2i --env ID -n STEPS``, ``-f LOG_DIR``, ``--optimize``,
``--eval-freq``, ``--save-freq``, ``-tb``, ``--gym-packages``, ...). For ``train``, this
package's ``hyperparams/r2i.yml`` is the config file unless ``--conf-file`` names another.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from r2i_agent.zoo import ALGO, HYPERPARAMS, register

USAGE = "usage: python -m r2i_agent.zoo {train,enjoy} --algo r2i --env ENV_ID [zoo options]"


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] not in ("train", "enjoy"):
        print(USAGE, file=sys.stderr)
        return 0 if args[:1] in (["-h"], ["--help"]) else 2
    command, rest = args[0], args[1:]
    register()
    if "--algo" not in rest:
        rest = ["--algo", ALGO, *rest]
    if command == "train":
        from rl_zoo3.train import train as run

        if "--conf-file" not in rest and "-conf" not in rest:
            rest += ["--conf-file", str(HYPERPARAMS)]
    else:
        from rl_zoo3.enjoy import enjoy as run
    saved = sys.argv
    sys.argv = [f"rl_zoo3 {command}", *rest]  # the zoo parses sys.argv itself
    try:
        run()
    finally:
        sys.argv = saved
    return 0


if __name__ == "__main__":
    sys.exit(main())
