"""Lists the scenarios: every module of this package that defines ``DESCRIPTION`` and ``main``."""
import importlib
import pkgutil

import scenarios


def main() -> None:
    print("Scenarios (run with: python -m scenarios.NAME [--quick] [--trials N] [--seed S] [--jobs J] [--meshcat]):")
    for info in sorted(pkgutil.iter_modules(scenarios.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"scenarios.{info.name}")
        if hasattr(module, "main"):
            print(f"  {info.name:24s} {getattr(module, 'DESCRIPTION', '').strip().splitlines()[0]}")


if __name__ == "__main__":
    main()
