# The documentation site: `mkdocs serve` (http://127.0.0.1:8000), `mkdocs build --strict` (site/).
# pip install -e '.[docs]' (the test extra includes it; tests/test_docs.py builds it strictly).
site_name: ThrowLab
site_description: Human-in-the-loop rating studies of a robot that learns to throw
docs_dir: docs
site_dir: site
# Works from the file system and offline: relative links to .../index.html, no fonts or
# scripts from elsewhere (tests/test_docs.py checks the built HTML).
use_directory_urls: false
theme:
  name: material
  font: false  # the system's fonts, not Google Fonts
  features:
    - navigation.sections
    - navigation.top
    - search.highlight
    - content.code.copy
  palette:
    - scheme: default
      primary: indigo
hooks:
  - docs/hooks/study_file.py
exclude_docs: |
  hooks/
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - attr_list
  - pymdownx.highlight
  - pymdownx.superfences
# A page added under docs/ but not (yet) in the nav is still built and only noted (the lead adds
# it to the nav); a link to a page or anchor that does not exist fails the strict build.
validation:
  omitted_files: info
  not_found: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Install: install.md
  - Running a study:
      - The study server: study-server.md
      - The study file: study-file.md
      - The experimenter dashboard: dashboard.md
      - The study report: report.md
      - The real robot: real-robot.md
      - An online study: online.md
  - Learners:
      - The learner protocol: learners.md
      - "speed: the speed-axis search": learners-speed.md
      - "ordinal: a rating model": ordinal.md
      - Rating conditions: conditions.md
      - PoWER and the joint limits: reproduce/limits.md
  - Simulation:
      - The scene: scene.md
      - The simulated study: simulated-study.md
      - Sensitivity: sensitivity.md
      - Sensitivity, cell by cell: sensitivity/sensitivity.md
      - Simulated study summary: reproduce/summary.md
      - Tuning the learner: reproduce/tuning.md
  - Operating:
      - Deployment: deployment.md
      - Several hosts: deployment-several-hosts.md
      - Reliability and security: reliability-security.md
      - Scale and measurements: server-measurements.md
      - "Load: 1 worker": load/workers-1.md
      - "Load: 2 workers": load/workers-2.md
      - "Load: 3 workers": load/workers-3.md
  - Reference:
      - API: api.md
      - Data dictionary: data-dictionary.md
      - Command line: command-line.md
      - Where things live: layout.md
  - Development:
      - Tests and CI: development.md
      - Mutation testing: mutation.md
      - The 3D view's latency: view.md
