"""prism_loc entry point: `python launch.py` opens the studio on the bundled sample,
`python launch.py <command> ...` runs a headless command (`python launch.py --help` lists them)."""

from app.entry import main

if __name__ == "__main__":
    raise SystemExit(main())
