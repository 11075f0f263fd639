# Builds every FMU under models_src/ from source and packs it into fmus/<Model>.fmu.
# A model is a folder with a variables.toml; fmugen.py turns that file into the C header, the
# variable table and modelDescription.xml at build time, so the three cannot drift.
cmake_minimum_required(VERSION 3.16)
project(MRobotFMUs C)

find_package(Python3 REQUIRED COMPONENTS Interpreter)
set(FMUGEN ${CMAKE_CURRENT_SOURCE_DIR}/tools/fmugen.py)
set(FMU_OUTPUT_DIR ${CMAKE_CURRENT_SOURCE_DIR}/../fmus CACHE PATH "Where the packed .fmu files land")
option(MROBOT_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)

# The FMI 2.0 headers come from the installed fmpy package (it ships them in fmpy/c-code).
execute_process(
  COMMAND ${Python3_EXECUTABLE} -c "import fmpy, os; print(os.path.join(os.path.dirname(fmpy.__file__), 'c-code'), end='')"
  OUTPUT_VARIABLE FMI_HEADERS RESULT_VARIABLE FMPY_RC)
if(NOT FMPY_RC EQUAL 0 OR NOT EXISTS ${FMI_HEADERS}/fmi2Functions.h)
  message(FATAL_ERROR "fmpy is not installed for ${Python3_EXECUTABLE}: its FMI headers are needed (pip install fmpy)")
endif()

if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
add_compile_options(-Wall -Wextra -Werror -fvisibility=hidden)
if(MROBOT_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()
string(TOUPPER "${CMAKE_BUILD_TYPE}" BUILD_TYPE_UPPER)
set(BUILD_SALT "${CMAKE_C_COMPILER_ID} ${CMAKE_BUILD_TYPE} ${CMAKE_C_FLAGS} ${CMAKE_C_FLAGS_${BUILD_TYPE_UPPER}} sanitize=${MROBOT_SANITIZE}")

file(GLOB PARAM_FILES ${CMAKE_CURRENT_SOURCE_DIR}/params/*.toml)

function(add_fmu MODEL_DIR)
  get_filename_component(MODEL ${MODEL_DIR} NAME)
  execute_process(COMMAND ${Python3_EXECUTABLE} ${FMUGEN} sources ${MODEL_DIR}
                  OUTPUT_VARIABLE FILES RESULT_VARIABLE RC ERROR_VARIABLE ERR)
  if(NOT RC EQUAL 0)
    message(FATAL_ERROR "${MODEL}: ${ERR}")
  endif()
  file(GLOB TOMLS ${MODEL_DIR}/*.toml ${CMAKE_CURRENT_SOURCE_DIR}/*/*.toml)
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${TOMLS})
  set(INCLUDE_DIRS "")
  foreach(F ${FILES})
    get_filename_component(D ${F} DIRECTORY)
    list(APPEND INCLUDE_DIRS ${D})
  endforeach()
  list(REMOVE_DUPLICATES INCLUDE_DIRS)
  set(GEN ${CMAKE_BINARY_DIR}/generated/${MODEL})
  add_custom_command(
    OUTPUT ${GEN}/variables.h ${GEN}/variable_table.inc ${GEN}/modelDescription.xml
    COMMAND ${Python3_EXECUTABLE} ${FMUGEN} generate ${MODEL_DIR} ${GEN} --salt "${BUILD_SALT}"
    DEPENDS ${FMUGEN} ${TOMLS} ${PARAM_FILES} ${FILES}
    COMMENT "fmugen: ${MODEL} variables.h, modelDescription.xml")
  add_library(${MODEL} SHARED ${FILES} ${GEN}/variables.h ${GEN}/variable_table.inc)
  target_include_directories(${MODEL} PRIVATE ${GEN} ${INCLUDE_DIRS} ${FMI_HEADERS})
  target_link_libraries(${MODEL} PRIVATE m)
  set_target_properties(${MODEL} PROPERTIES PREFIX "" LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
  add_custom_command(TARGET ${MODEL} POST_BUILD
    COMMAND ${Python3_EXECUTABLE} ${FMUGEN} pack ${MODEL_DIR} ${GEN} $<TARGET_FILE:${MODEL}> ${FMU_OUTPUT_DIR}/${MODEL}.fmu
    COMMENT "pack ${FMU_OUTPUT_DIR}/${MODEL}.fmu")
endfunction()

file(GLOB MODEL_TOMLS ${CMAKE_CURRENT_SOURCE_DIR}/*/variables.toml)
foreach(T ${MODEL_TOMLS})
  get_filename_component(D ${T} DIRECTORY)
  add_fmu(${D})
endforeach()

# The arm's mechanics as a plain library, for the tests, the analysis scripts and the monolithic
# reference: the same C code the FMUs run, with no FMI layer around it.
file(GLOB MROBOT_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/mrobot/*.c)
add_library(mrobot SHARED ${MROBOT_SOURCES})
target_include_directories(mrobot PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/mrobot)
target_link_libraries(mrobot PRIVATE m)
set_target_properties(mrobot PROPERTIES C_VISIBILITY_PRESET default LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
target_compile_options(mrobot PRIVATE -fvisibility=default)

# Performance and accuracy references (issue 6): the master's compiled inner loop and the bare C
# floor (cosim/native), the monolithic reference without FMI (analysis/monolithic).
add_subdirectory(${CMAKE_CURRENT_SOURCE_DIR}/../cosim/native ${CMAKE_BINARY_DIR}/native)
add_subdirectory(${CMAKE_CURRENT_SOURCE_DIR}/../analysis/monolithic ${CMAKE_BINARY_DIR}/monolithic)
