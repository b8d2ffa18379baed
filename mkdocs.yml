site_name: nlp_isac
site_description: Secure UAV-enabled ISAC design by nonlinear and convex optimization
docs_dir: docs
strict: true
validation:                     # every one of these fails the --strict build
  omitted_files: warn           # a page not in the nav
  not_found: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn                 # a link to a heading that is not there

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

hooks:
  - scripts/mkdocs_hooks.py

watch:
  - nlp_isac
  - data

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences:
      custom_fences:            # ```mermaid blocks drawn by mermaid.js (docs/design/layers.md)
        - name: mermaid
          class: mermaid
          format: !!python/name:pymdownx.superfences.fence_code_format
  - pymdownx.highlight
  - pymdownx.arithmatex:
      generic: true

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            merge_init_into_class: true

nav:
  - Home: index.md
  - User guide:
      - Methods and schemes: methods.md
      - Scenarios: scenarios.md
      - Command line: cli.md
      - Python: python.md
      - File formats: formats.md
      - What is checked and refused: trust.md
  - Studies:
      - The paper scenario: studies/paper-scenario.md
      - The paper's Monte Carlo study: studies/monte-carlo.md
      - The joint NLP at any array size: studies/array-size.md
      - The whole command, as a user waits for it: studies/whole-command.md
      - How far from the best design: studies/global.md
      - Several nodes, disks, budgets: studies/nodes.md
      - Several users, the rate against K: studies/users.md
      - The paper's figures: studies/figures.md
  - Examples:
      - A warm-start study: examples/warm-start.md
      - The methods against the global bound: examples/solver-comparison.md
  - Theory:
      - Reading the paper: paper.md
      - The joint NLP's decision spaces: theory/joint-nlp.md
      - The global method and its bound: theory/global.md
  - Design:
      - Layout and development: design/layout.md
      - The layers: design/layers.md
      - Internal contracts: design/contracts.md
      - Files and provenance: design/files.md
      - The joint NLP: design/joint_nlp.md
      - Proofs behind the steps and the global method: design/proofs.md
      - The slot algebra: design/slot_algebra.md
      - The CasADi graphs: design/symbolic.md
      - The steering subspace: design/subspace.md
      - Error disks: design/uncertainty.md
  - API reference:
      - Overview: api/index.md
      - Scenario: api/scenario.md
      - Solving: api/solving.md
      - Results and verification: api/result.md
      - Options: api/options.md
      - Model: api/model.md
      - Files: api/storage.md
      - Studies: api/studies.md
      - Methods inside: api/methods.md
      - Global method: api/globalopt.md
