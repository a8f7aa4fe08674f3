site_name: jfmaps
site_description: A JAX engine for non-rigid 3D shape correspondence with functional maps
docs_dir: pages
site_dir: site
strict: true
hooks:
  - hooks.py
extra_css:
  - stylesheets/extra.css
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow
  palette:
    - scheme: default
      primary: indigo
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [..]
          options:
            extensions:
              - griffe_names.py:SplitNames
            docstring_style: google
            docstring_options:
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            members_order: source
            separate_signature: true
            show_signature_annotations: true
            signature_crossrefs: false
            merge_init_into_class: true
            heading_level: 2
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Functional maps in pictures: pictures.md
  - Guides:
      - The default recipe and why: recipe.md
      - Datasets and jfmaps evaluate: datasets.md
      - Function transfer: transfer.md
      - Learning: learning.md
      - Dense meshes: dense.md
      - Point clouds: point-clouds.md
      - Conventions: conventions.md
  - Command line: cli.md
  - Python API:
      - Meshes and point clouds: api/meshes.md
      - Laplacians and eigenbases: api/bases.md
      - Descriptors: api/descriptors.md
      - Functional map solve: api/fmap.md
      - Matching: api/matching.md
      - Refinement: api/refinement.md
      - Evaluation and data: api/evaluation.md
      - Function transfer: api/transfer.md
      - Learning: api/learning.md
      - Pictures: api/viz.md
  - Benchmarks: benchmarks.md
