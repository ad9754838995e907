"""Fresh Zenoh passwords for the compose deployment: ``python deploy/zenoh/make_credentials.py``.

The users are the user names of the ACL subjects in router.json5 (read with Zenoh's own JSON5 parser; run it
with the venv's Python, which has eclipse-zenoh and cpod). For each user it writes a random password to
``secrets/<user>.password`` (mode 600; compose mounts it in that service's container only) and the router's
dictionary ``credentials.txt`` (``user:password`` lines, mode 600), as ``cpod run`` does for each run
(cpod_common.runner.access_control). ``--keep`` keeps the passwords that already exist and only makes the missing
ones. Restart the router and the services afterwards.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cpod_common.runner.access_control import new_password, password_file, write_credentials

HERE = Path(__file__).resolve().parent


def acl_users(config: Path) -> list[str]:
    import zenoh

    subjects = json.loads(zenoh.Config.from_file(str(config)).get_json("access_control/subjects")) or []
    users = [u for s in subjects for u in (s.get("usernames") or [])]
    if not users:
        raise SystemExit(f"{config}: no usernames in access_control/subjects")
    return list(dict.fromkeys(users))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", type=Path, default=HERE / "router.json5", help="the router config [%(default)s]")
    p.add_argument("--out", type=Path, default=HERE, help="folder of credentials.txt and secrets/ [%(default)s]")
    p.add_argument("--keep", action="store_true", help="keep existing passwords, make only the missing ones")
    args = p.parse_args(argv)
    passwords = {}
    for user in acl_users(args.config):
        path = password_file(args.out, user)
        old = path.read_text().splitlines()[0].strip() if args.keep and path.is_file() else ""
        passwords[user] = old or new_password()
    write_credentials(args.out, passwords)
    print(f"{len(passwords)} users ({', '.join(passwords)}): {args.out / 'credentials.txt'}, "
          f"{args.out / 'secrets'}/<user>.password")
    return 0


if __name__ == "__main__":
    sys.exit(main())
