"""fmugen: one source of truth per FMU, its ``variables.toml``, turned into the C header, the C
variable tables, modelDescription.xml (FMI 2.0 and 3.0) and the .fmu at build time.

Modules, each importing only those listed before it:
    params    the parameter files (models_src/params/) and the start values they give variables
    value_types  the value types (FMI 2.0's four, FMI 3.0's own), their ranges, enumeration types
    spec      variables.toml loaded and checked (load_model, the format), the C files of a model
    capabilities  what each build offers: its XML's capability flags, the functions it refuses
              and why, the log categories (one table for the XML, the C and the tests)
    fmi2      FMI 2.0 modelDescription.xml, and the XML writing FMI 3.0 shares
    fmi3      FMI 3.0 and Scheduled Execution modelDescription.xml, buildDescription.xml
    c_code    variables.h and the variable (and clock) tables
    pack      the instantiation tokens, the generated files of a build, the .fmu archives
    __main__  the command line: ``python -m models_src.tools.fmugen --help`` from the checkout's root

Analysis scripts read the models through the public functions of params and spec
(load_params, start_values, load_model, model_defaults, group_defaults).
"""
