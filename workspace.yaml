load_from:
  - python_module:
      module_name: vlmimic_pipeline.definitions
      working_directory: .
