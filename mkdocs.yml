site_name: optas
site_description: Optimization-based task specification for robotics on symbolic (CasADi) robot models
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: false  # pages open from the file system too (site/index.html), no server needed

hooks:
  - docs/hooks.py

exclude_docs: |
  hooks.py

theme:
  name: material
  font: false  # no Google Fonts: the pages work offline
  features:
    - navigation.sections
    - content.code.copy

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            # Parameters typed only in the signature are fine; a few public functions have none there
            # yet (builder robots/tasks/dt, visualize plan arguments): listed for their owners.
            docstring_options:
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            members_order: source
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]
            heading_level: 2

not_in_nav: |
  generated/examples/*/

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Problem types: problem-types.md
  - Solvers and the fast path: solvers.md
  - Examples:
      - generated/examples/index.md
      - The paper's experiment 2: generated/examples/experiment2.md
      - The paper's experiment 1: generated/examples/experiment1.md
      - The paper's code example: generated/examples/code_example.md
      - Planar IK: generated/examples/planar_ik.md
      - Figure of eight: generated/examples/figure_eight.md
      - Figure of eight, a joint held: generated/examples/figure_eight_param.md
      - Dual arm: generated/examples/dual_arm.md
      - Point-mass planner: generated/examples/point_mass_planner.md
      - Point-mass MPC: generated/examples/point_mass_mpc.md
      - MPC fed its measured state: generated/examples/measured_state_mpc.md
      - Arm MPC, real-time iterations: generated/examples/arm_mpc.md
      - Pose-IK data set: generated/examples/ik_dataset.md
      - Mixed integer: generated/examples/mixed_integer.md
      - Pushing: generated/examples/pushing.md
      - Sphere collision: generated/examples/sphere_collision.md
      - Collision-free IK: generated/examples/collision_ik.md
      - Collision-free plans: generated/examples/collision_plan.md
      - Torque control: generated/examples/torque_control.md
      - Minimum time: generated/examples/minimum_time.md
  - Collision avoidance: collision.md
  - Batch solving: batch.md
  - ROS: ros.md
  - API reference:
      - api/index.md
      - OptimizationBuilder: api/builder.md
      - Problem types: api/optimization.md
      - Models: api/models.md
      - Shipped robots: api/robots.md
      - Solvers: api/solvers.md
      - Batch solving: api/batch.md
      - Spatial maths: api/spatialmath.md
      - SXContainer: api/sx_container.md
      - Linear algebra: api/linalg.md
      - Managers (templates): api/templates.md
      - Collision geometry: api/collision.md
      - Visualisation: api/visualize.md
      - Exceptions: api/exceptions.md
  - Changelog: changelog.md
