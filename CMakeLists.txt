cmake_minimum_required(VERSION 3.18...3.31)
project(safetyfilter_core LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
find_package(Python 3.10 COMPONENTS Interpreter Development.Module REQUIRED)
execute_process(COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
                OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
find_package(nanobind CONFIG REQUIRED)
# Eigen's headers come from the cmeel-eigen wheel (a build requirement): its prefix is a folder on sys.path
execute_process(COMMAND "${Python_EXECUTABLE}" -c
  "import os, sys; print(next(os.path.join(p, 'cmeel.prefix') for p in sys.path if os.path.isdir(os.path.join(p, 'cmeel.prefix', 'share', 'eigen3'))))"
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE CMEEL_PREFIX RESULT_VARIABLE CMEEL_FOUND)
find_package(Eigen3 3.4 CONFIG REQUIRED PATHS "${CMEEL_PREFIX}" NO_DEFAULT_PATH)
nanobind_add_module(_core NB_STATIC src/core/bindings.cpp)
target_include_directories(_core PRIVATE src/core)
target_link_libraries(_core PRIVATE Eigen3::Eigen)
target_compile_options(_core PRIVATE -O2)
install(TARGETS _core LIBRARY DESTINATION safetyfilter)
