# The docs site: `make docs` builds it into site/ (mkdocs-material); the tests build it with
# --strict, so a broken link or a page missing from the navigation fails.
site_name: swimbench
site_description: Trajectory optimisation against reinforcement learning on articulated swimmers
docs_dir: docs
site_dir: site
strict: true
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
  - Using swimbench:
      - Gait files: gaits.md
      - Your own learner or controller: plugins.md
  - Why it is built so:
      - Design: design.md
      - The Fourier search: optimisation.md
      - Learning settings: learning.md
      - Reproducibility: reproducibility.md
  - Examples:
      - BGPS, low Re, distance: examples/bgps-low-distance-r0.15/README.md
