"""The documentation holds together: the README's measurement table is docs/results.md's headline table, and every
repository path a docstring, comment or document cites exists (the repository cites only its own files)."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"
# a cited repository path: a top-level folder of this repository, then a file with an extension we write
CITED = re.compile(r"(?<![\w./-])((?:leafsystems|diagrams|models|scenarios|tests|benchmarks|docs)/[\w./-]*\w\.(?:py|md|yaml|"
                   r"urdf|npz|obj|svg|json))\b")
SOURCES = [p for d in ("leafsystems", "diagrams", "models", "scenarios", "tests", "benchmarks", "docs")
           for p in (ROOT / d).rglob("*") if p.suffix in (".py", ".md", ".yaml", ".urdf")] + [ROOT / "README.md",
                                                                                           ROOT / "Makefile"]


def _block(text: str, where: str) -> str:
    assert BEGIN in text and END in text, f"{where} has no {BEGIN} … {END} block"
    return text.split(BEGIN, 1)[1].split(END, 1)[0].strip()


def test_readme_table_is_the_headline_table_of_results_md():
    readme = (ROOT / "README.md").read_text()
    results = (ROOT / "docs" / "results.md").read_text()
    assert _block(readme, "README.md") == _block(results, "docs/results.md")


def test_every_cited_repository_path_exists():
    missing = []
    for src in SOURCES:
        for m in CITED.finditer(src.read_text(errors="replace")):
            path = m.group(1).rstrip(".")
            if "*" in path or "NAME" in path or "LINK" in path or "CASE" in path:
                continue  # a pattern, not a file
            if not (ROOT / path).exists():
                missing.append(f"{src.relative_to(ROOT)}: {path}")
    assert not missing, "cited paths that are not in the repository:\n" + "\n".join(missing)


def test_no_citation_of_notes_outside_the_repository():
    offenders = [str(p.relative_to(ROOT)) for p in SOURCES if p.suffix in (".py", ".md")
                 and re.search(r"drake_notes|\.\./shared", p.read_text(errors="replace"))
                 # these two read input data kept beside the repository (the meshes, the CHUI benchmark): a path, not a
                 # citation
                 and p.name not in ("make_fanuc_meshes.py", "registration_benchmark.py", "test_docs.py")
                 and "meshes" not in p.parts]
    assert not offenders, f"cite files outside the repository: {offenders}"
