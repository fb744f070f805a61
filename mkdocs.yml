# The docs site: `make docs` builds it into site/ (mkdocs-material); the tests build it with
# --strict, so a broken link or a page missing from the navigation fails.
site_name: swimbench
site_description: Trajectory optimisation against reinforcement learning on articulated swimmers
docs_dir: docs
site_dir: site
strict: true
# a link to a missing heading is a warning, so --strict fails on it too
validation:
  anchors: warn
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
nav:
  - Home: index.md
  - Results:
      - The paper grid: results/paper.md
      - The sensitivity study: results/sensitivity.md
      - Findings: findings.md
      - Performance records: results/performance.md
  - Using swimbench:
      - The swimmer and the environment: environment.md
      - The command line: command-line.md
      - Optimal gaits and MPC: optimal-gaits.md
      - N-link swimmers: links.md
      - Learning: learning.md
      - The bench and its configs: bench.md
      - The sensitivity study: sensitivity.md
      - The robustness track: robustness.md
      - Gait files: gaits.md
      - Your own learner or controller: plugins.md
  - Why it is built so:
      - Design: design.md
      - The Fourier search: optimisation.md
      - Reliability: reliability.md
      - Tests: tests.md
      - Performance: performance.md
      - Reproducibility: reproducibility.md
  - Examples:
      - BGPS, low Re, distance: examples/bgps-low-distance-r0.15/README.md
