# The docs site: `mkdocs build --strict` (scripts/test.sh) or `mkdocs serve` to read it locally.
site_name: UIVNav
site_description: Underwater information-driven vision-based navigation via imitation learning
docs_dir: docs
site_dir: site
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
hooks:
  - scripts/docs_hooks.py  # writes the CLI reference from the argparse parser at build time
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
validation:
  links:
    not_found: warn
    anchors: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts: concepts.md
  - Design and contracts: design.md
  - CLI reference: cli.md
  - Results:
      - Results: results.md
      - Benchmark report: benchmark/report.md
      - "Coverage at 300 m": coverage/report.md
  - Performance notes: performance.md
  - Deployment guide: deployment.md
  - "Confined water: the safety layer": safety.md
  - "Covering the reef: the survey memory": memory.md
  - Scale-out: scale-out.md
  - Stages in depth:
      - Perception: perception/README.md
      - Your own footage: own-footage.md
      - Policy: policy/README.md
      - Render gallery: gallery/README.md
