# The docs site: `make docs` builds it into site/ (strict: a broken link, a missing anchor or a
# page left out of the nav fails the build; `make test` runs it). Offline: no plugin fetches
# anything at build time and the theme loads no web fonts.
site_name: flatcell
site_description: "Dual-arm fabric flattening: annotation, simulation, learning and monitoring"
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: false

theme:
  name: material
  font: false          # no Google Fonts: the system's fonts, so the site works offline
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

plugins:
  - search             # built in: the index is built locally, searched in the browser

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

markdown_extensions:
  - toc:
      permalink: true
  - tables
  - admonition
  - attr_list
  - fenced_code

exclude_docs: |
  *.py

nav:
  - Home: index.md
  - Architecture and the data path: architecture.md
  - Labelling: labelling.md
  - Jobs and REST clients: jobs.md
  - The API: api.md
  - The simulated cell: simulation.md
  - Perception for any table: perception.md
  - Beyond the paper's starts: starts.md
  - Imitation learning: learning.md
  - Reinforcement learning: rl.md
  - Monitoring: monitoring.md
  - The real cell:
      - Overview: real-cell.md
      - DENSO arms: real-denso.md
      - ATI sensors: real-ati.md
      - Camera: real-camera.md
  - Operations:
      - Disk, backup, compose: operations.md
      - Configuration: configuration.md
      - Robustness: robustness.md
      - API limits: api-limits.md
      - Decoding uploads: decoding.md
      - Reaching the 3-D viewer: viewer-access.md
  - Command line: cli.md
  - The test suite: testing.md
  - Benchmarks: benchmarks.md
  - Choices written down: choices.md
