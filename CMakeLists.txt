# The one build of all C code: the FMUs (models_src/), the master's compiled inner loop
# (cosim/engine/native/), and the programs above the product that measure it: the bare C master
# (analysis/benchmarks/) and the monolithic reference (analysis/monolithic/).
#
#     cmake -S . -B build -DCMAKE_BUILD_TYPE=Release && cmake --build build -j 2
cmake_minimum_required(VERSION 3.16)
project(MRobot C)

find_package(Python3 REQUIRED COMPONENTS Interpreter)
set(FMU_OUTPUT_DIR ${CMAKE_CURRENT_SOURCE_DIR}/fmus CACHE PATH "Where the packed .fmu files land")
option(MROBOT_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
# OFF for the product alone (the wheel's build in setup.py): the FMUs and the compiled loop.
option(MROBOT_BUILD_ANALYSIS "Also build the programs that measure the product" ON)

# The standard's FMI 2.0 headers, vendored in models_src/common/vendor/fmi2 (FMI 3.0's beside them):
# the FMUs find theirs through the files fmugen.py lists; FMI_HEADERS is for the other FMI 2.0 code
# (the crash-isolation proxy and worker, the bare C master).
set(FMI_HEADERS ${CMAKE_CURRENT_SOURCE_DIR}/models_src/common/vendor/fmi2)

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
# Part of every FMU's GUID: a build with other flags is another binary (see fmugen/pack.py).
string(TOUPPER "${CMAKE_BUILD_TYPE}" BUILD_TYPE_UPPER)
set(BUILD_SALT "${CMAKE_C_COMPILER_ID} ${CMAKE_BUILD_TYPE} ${CMAKE_C_FLAGS} ${CMAKE_C_FLAGS_${BUILD_TYPE_UPPER}} sanitize=${MROBOT_SANITIZE}")

# Used by models_src/ and analysis/monolithic/ alike: the generator's command (the package run with
# -m from the checkout's root, every path it is given absolute) and its source files (what the
# generated files depend on besides the model's).
set(FMUGEN ${CMAKE_COMMAND} -E chdir ${CMAKE_CURRENT_SOURCE_DIR} ${Python3_EXECUTABLE} -m models_src.tools.fmugen)
file(GLOB FMUGEN_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/models_src/tools/fmugen/*.py)
file(GLOB MROBOT_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/models_src/mrobot/*.c)

add_subdirectory(models_src)
add_subdirectory(cosim/engine/native)
add_subdirectory(cosim/fmi/isolation)
if(MROBOT_BUILD_ANALYSIS)
  add_subdirectory(analysis/benchmarks)
  add_subdirectory(analysis/monolithic)
endif()
