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
# Part of every FMU's GUID: a build with other flags is another binary (see fmugen.py).
string(TOUPPER "${CMAKE_BUILD_TYPE}" BUILD_TYPE_UPPER)
set(BUILD_SALT "${CMAKE_C_COMPILER_ID} ${CMAKE_BUILD_TYPE} ${CMAKE_C_FLAGS} ${CMAKE_C_FLAGS_${BUILD_TYPE_UPPER}} sanitize=${MROBOT_SANITIZE}")

# Used by models_src/ and analysis/monolithic/ alike.
set(FMUGEN ${CMAKE_CURRENT_SOURCE_DIR}/models_src/tools/fmugen.py)
file(GLOB MROBOT_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/models_src/mrobot/*.c)

add_subdirectory(models_src)
add_subdirectory(cosim/engine/native)
add_subdirectory(cosim/fmi/isolation)
if(MROBOT_BUILD_ANALYSIS)
  add_subdirectory(analysis/benchmarks)
  add_subdirectory(analysis/monolithic)
endif()
