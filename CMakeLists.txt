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
# Eigen and Pinocchio (with its Boost, urdfdom and coal) come from cmeel wheels (build requirements:
# cmeel-eigen, libpinocchio[build]): cmeel lists their prefixes (folders on sys.path)
execute_process(COMMAND "${Python_EXECUTABLE}" -m cmeel cmake
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE CMEEL_PREFIXES ERROR_QUIET RESULT_VARIABLE CMEEL_FAILED)
if(CMEEL_FAILED OR NOT CMEEL_PREFIXES)
  message(FATAL_ERROR "the build Python has no cmeel prefix (pip install cmeel-eigen 'libpinocchio[build]')")
endif()
string(REPLACE ":" ";" CMEEL_PREFIXES "${CMEEL_PREFIXES}")
list(PREPEND CMAKE_PREFIX_PATH ${CMEEL_PREFIXES})
find_package(Eigen3 3.4 CONFIG REQUIRED)
find_package(pinocchio CONFIG REQUIRED)
# the library the extension links: its folder (a cmeel prefix) is the build tree's run path
get_target_property(PINOCCHIO_LIB pinocchio::pinocchio_default IMPORTED_LOCATION_RELEASE)
get_filename_component(PINOCCHIO_LIBDIR "${PINOCCHIO_LIB}" DIRECTORY)
message(STATUS "Pinocchio ${pinocchio_VERSION}: ${PINOCCHIO_LIB}")
# kinematics.cpp and model_text.cpp: the files with Pinocchio's headers (most of the build time; the model's
# deserialization apart, so that they compile in parallel), beside the bindings
nanobind_add_module(_core NB_STATIC src/core/bindings.cpp src/core/kinematics.cpp src/core/model_text.cpp)
target_include_directories(_core PRIVATE src/core)
# numpy's C headers: bindings.cpp reads a state array's fields through their inline accessors (no numpy API call)
execute_process(COMMAND "${Python_EXECUTABLE}" -c "import numpy; print(numpy.get_include())"
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE NUMPY_INCLUDE RESULT_VARIABLE NUMPY_FAILED)
if(NUMPY_FAILED OR NOT NUMPY_INCLUDE)
  message(FATAL_ERROR "the build Python has no numpy (a build requirement: its C headers)")
endif()
target_include_directories(_core PRIVATE "${NUMPY_INCLUDE}")
target_link_libraries(_core PRIVATE Eigen3::Eigen pinocchio::pinocchio_default)
target_compile_options(_core PRIVATE -O2)
# libpinocchio_default.so is in site-packages/cmeel.prefix/lib: installed, the extension is in
# site-packages/safetyfilter; built in place (src/safetyfilter or build/*), the build's own prefix
set_target_properties(_core PROPERTIES BUILD_RPATH "${PINOCCHIO_LIBDIR}"
                      INSTALL_RPATH "$ORIGIN/../cmeel.prefix/lib")
install(TARGETS _core LIBRARY DESTINATION safetyfilter)
