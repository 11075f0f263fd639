# Crash isolation (cosim/fmi/isolation.py): the proxy an isolated instance loads in place of its FMU's
# binary (build/lib/libfmi2proxy.so) and the worker process that runs the real binary
# (build/bin/fmi2_worker).
add_library(fmi2proxy SHARED ${CMAKE_CURRENT_SOURCE_DIR}/fmi2_proxy.c)
target_include_directories(fmi2proxy PRIVATE ${FMI_HEADERS})
target_link_libraries(fmi2proxy PRIVATE ${CMAKE_DL_LIBS})
set_target_properties(fmi2proxy PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
add_executable(fmi2_worker ${CMAKE_CURRENT_SOURCE_DIR}/fmi2_worker.c)
target_include_directories(fmi2_worker PRIVATE ${FMI_HEADERS})
target_link_libraries(fmi2_worker PRIVATE ${CMAKE_DL_LIBS})
set_target_properties(fmi2_worker PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
