# The monolithic reference (build/bin/mrobot_monolithic): each model's own C sources compiled
# once more, with model_part.c and -D renames of the symbols every model defines (model_* and the
# fmu_* helpers of the shared layer), and linked into one program with the arm math, without
# the FMU core and its FMI layers. Included from the root CMakeLists.txt after models_src/ (whose FMU targets generate
# the headers used here).
set(MONO_MODELS MRobotArm Motor8526Drive MRobotSupervisor Pendulum TestSignal)
# model_outputs (optional, MODEL_HAS_OUTPUTS) is renamed too so two models with it still link; the
# monolithic program never needs it: like the master, it reads a part's outputs only right after
# the part's step (or its initialization), never after new inputs without a step. The Model
# Exchange functions (model_get_states, model_set_states, model_evaluate) likewise.
set(MONO_RENAMED model_apply_parameters model_initialize model_step model_outputs model_get_states
    model_set_states model_evaluate fmu_log fmu_real_name fmu_require fmu_calloc fmu_free)
set(MONO_PARTS "")
set(MONO_OBJECTS "")
foreach(M ${MONO_MODELS})
  if(NOT TARGET ${M})
    continue()   # a model that is not (yet) built is simply not linked in
  endif()
  set(DIR ${CMAKE_SOURCE_DIR}/models_src/${M})
  execute_process(COMMAND ${FMUGEN} sources ${DIR} OUTPUT_VARIABLE FILES RESULT_VARIABLE RC)
  if(NOT RC EQUAL 0)
    message(FATAL_ERROR "monolithic: fmugen sources ${M} failed")
  endif()
  set(SOURCES "")
  set(INCLUDES ${CMAKE_BINARY_DIR}/generated/${M} ${CMAKE_CURRENT_SOURCE_DIR})
  foreach(F ${FILES})
    get_filename_component(D ${F} DIRECTORY)
    get_filename_component(D ${D} ABSOLUTE BASE_DIR ${CMAKE_SOURCE_DIR})
    list(APPEND INCLUDES ${D})
    # the model's own sources only: the FMI layer is what this program leaves out, and the
    # arm math (mrobot/) is linked once for all models below
    if(F MATCHES "\\.c$" AND NOT F MATCHES "/models_src/(common|mrobot)/")
      get_filename_component(F ${F} ABSOLUTE BASE_DIR ${CMAKE_SOURCE_DIR})
      list(APPEND SOURCES ${F})
    endif()
  endforeach()
  list(REMOVE_DUPLICATES INCLUDES)
  add_library(mono_${M} OBJECT ${CMAKE_CURRENT_SOURCE_DIR}/model_part.c ${SOURCES})
  target_include_directories(mono_${M} PRIVATE ${INCLUDES})
  set(DEFS PART=${M})
  foreach(S ${MONO_RENAMED})
    list(APPEND DEFS ${S}=${M}_${S})
  endforeach()
  target_compile_definitions(mono_${M} PRIVATE ${DEFS})
  add_dependencies(mono_${M} ${M})   # its generated variables.h
  list(APPEND MONO_OBJECTS $<TARGET_OBJECTS:mono_${M}>)
  string(APPEND MONO_PARTS "X(${M})\n")
endforeach()

file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/parts.inc.new "${MONO_PARTS}")
configure_file(${CMAKE_CURRENT_BINARY_DIR}/parts.inc.new ${CMAKE_CURRENT_BINARY_DIR}/parts.inc COPYONLY)
add_executable(mrobot_monolithic ${CMAKE_CURRENT_SOURCE_DIR}/monolithic.c ${MROBOT_SOURCES} ${MONO_OBJECTS})
target_include_directories(mrobot_monolithic PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_CURRENT_BINARY_DIR}
                           ${CMAKE_SOURCE_DIR}/models_src/mrobot
                           ${CMAKE_SOURCE_DIR}/analysis/benchmarks)  # plan_reader.h
target_link_libraries(mrobot_monolithic PRIVATE m)
set_target_properties(mrobot_monolithic PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
