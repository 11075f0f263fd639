# The master's compiled inner loop (build/lib/libcosimloop.so, loaded by cosim/native/__init__.py
# with ctypes) and the floor program (build/bin/cosim_floor) that runs the same loop on the same
# FMU binaries with no Python at all. Included from models_src/CMakeLists.txt.
add_library(cosimloop SHARED ${CMAKE_CURRENT_SOURCE_DIR}/cosim_loop.c)
target_compile_options(cosimloop PRIVATE -fvisibility=default)
set_target_properties(cosimloop PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)

add_executable(cosim_floor ${CMAKE_CURRENT_SOURCE_DIR}/floor.c ${CMAKE_CURRENT_SOURCE_DIR}/cosim_loop.c)
target_include_directories(cosim_floor PRIVATE ${FMI_HEADERS})
target_link_libraries(cosim_floor PRIVATE ${CMAKE_DL_LIBS})
set_target_properties(cosim_floor PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
