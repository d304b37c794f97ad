# shmtf as a ROS 2 package (colcon build) or a plain CMake project.
#
# Builds and installs:
#   - libshmtf (the C core with the public C API, shmtf.h) and the C++ header shmtf/buffer.hpp,
#     exported as the target shmtf::shmtf (find_package(shmtf)), plus lib/pkgconfig/shmtf.pc;
#   - the Python package shmtf (its extension shmtf._core built from the same core sources,
#     with the same flags as setup.py, so Python and C answer alike bit for bit);
#   - shmtf-writer and shmtf-dump in bin/, and as lib/shmtf/shmtf_writer and lib/shmtf/shmtf_dump
#     for `ros2 run shmtf ...`; the launch file share/shmtf/launch/shmtf_writer.launch.xml.
# With ament_cmake found (a ROS 2 workspace) the package is registered in the ament index.
# `pip install .` (setup.py) stays the way to install the Python package alone.
cmake_minimum_required(VERSION 3.16)

file(READ "${CMAKE_CURRENT_SOURCE_DIR}/VERSION" SHMTF_VERSION)
string(STRIP "${SHMTF_VERSION}" SHMTF_VERSION)
project(shmtf VERSION ${SHMTF_VERSION} LANGUAGES C CXX)

option(SHMTF_BUILD_PYTHON "Build and install the Python package (shmtf._core and its modules)" ON)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(ament_cmake QUIET)
include(GNUInstallDirs)
set(CMAKE_INSTALL_LIBDIR lib)  # ROS 2 installs libraries in lib/, not lib/<multiarch>

set(CORE ${CMAKE_CURRENT_SOURCE_DIR}/shmtf/core)
# The reading core: what libshmtf and the Python extension share (setup.py lists the same).
set(SHMTF_READER_SOURCES
  ${CORE}/text.c ${CORE}/names.c ${CORE}/query.c ${CORE}/segment.c ${CORE}/lookup.c ${CORE}/batch.c)
# The core's flags: the same as setup.py's (docs/c-api.md says why each is there).
set(SHMTF_CORE_FLAGS -O3 -Wall -Wextra -Wno-missing-field-initializers
  -fno-math-errno -fno-trapping-math -ffp-contract=off)

# ---------------------------------------------------------------- libshmtf
add_library(shmtf SHARED ${CORE}/api.c ${SHMTF_READER_SOURCES})
add_library(shmtf::shmtf ALIAS shmtf)
target_include_directories(shmtf
  PUBLIC
    $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/shmtf/include>
    $<INSTALL_INTERFACE:include/shmtf>
  PRIVATE ${CORE})
target_compile_options(shmtf PRIVATE ${SHMTF_CORE_FLAGS})
target_compile_definitions(shmtf PRIVATE SHMTF_BUILDING_LIBRARY
  SHMTF_VERSION_STRING="${PROJECT_VERSION}")
set_target_properties(shmtf PROPERTIES
  C_STANDARD 11 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF
  C_VISIBILITY_PRESET hidden
  VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR}.${PROJECT_VERSION_MINOR})
find_library(SHMTF_LIBRT rt)
target_link_libraries(shmtf PRIVATE m $<$<BOOL:${SHMTF_LIBRT}>:${SHMTF_LIBRT}>)

install(TARGETS shmtf EXPORT shmtfTargets
  LIBRARY DESTINATION lib ARCHIVE DESTINATION lib RUNTIME DESTINATION bin
  INCLUDES DESTINATION include/shmtf)
install(DIRECTORY shmtf/include/ DESTINATION include/shmtf)

set(PKGCONFIG_PREFIX "${CMAKE_INSTALL_PREFIX}")
configure_file(cmake/shmtf.pc.in ${CMAKE_CURRENT_BINARY_DIR}/shmtf.pc @ONLY)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/shmtf.pc DESTINATION lib/pkgconfig)

# ---------------------------------------------------------------- the Python package
if(SHMTF_BUILD_PYTHON)
  find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module)
  execute_process(COMMAND ${Python3_EXECUTABLE} -c "import numpy; print(numpy.get_include())"
    OUTPUT_VARIABLE SHMTF_NUMPY_INCLUDE OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE rc)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "numpy is needed to build shmtf._core (${Python3_EXECUTABLE} cannot import it)")
  endif()
  set(PYDIR lib/python${Python3_VERSION_MAJOR}.${Python3_VERSION_MINOR}/site-packages)

  Python3_add_library(shmtf_core MODULE WITH_SOABI
    ${CORE}/module.c ${SHMTF_READER_SOURCES} ${CORE}/store.c ${CORE}/cdr.c ${CORE}/ingest.c)
  set_target_properties(shmtf_core PROPERTIES OUTPUT_NAME _core C_STANDARD 11 C_EXTENSIONS OFF)
  target_include_directories(shmtf_core PRIVATE ${CORE} shmtf/include ${SHMTF_NUMPY_INCLUDE})
  target_compile_options(shmtf_core PRIVATE ${SHMTF_CORE_FLAGS})
  target_compile_definitions(shmtf_core PRIVATE NPY_NO_DEPRECATED_API=NPY_1_7_API_VERSION
    SHMTF_VERSION_STRING="${PROJECT_VERSION}")
  install(TARGETS shmtf_core LIBRARY DESTINATION ${PYDIR}/shmtf)

  # the conversions' kernels (shmtf.tf2_sensor_msgs, Buffer.transform): setup.py's shmtf._msgkernels
  Python3_add_library(shmtf_msgkernels MODULE WITH_SOABI ${CORE}/msgkernels.c)
  set_target_properties(shmtf_msgkernels PROPERTIES OUTPUT_NAME _msgkernels C_STANDARD 11 C_EXTENSIONS OFF)
  target_compile_options(shmtf_msgkernels PRIVATE -O3 -Wall -Wextra -ffp-contract=off)
  install(TARGETS shmtf_msgkernels LIBRARY DESTINATION ${PYDIR}/shmtf)

  # loading a recording (shmtf.bag): setup.py's shmtf._bagscan
  Python3_add_library(shmtf_bagscan MODULE WITH_SOABI ${CORE}/bagscan.c ${CORE}/bagload.c
    ${CORE}/cdr.c ${CORE}/store.c ${CORE}/names.c ${CORE}/segment.c ${CORE}/ingest.c)
  set_target_properties(shmtf_bagscan PROPERTIES OUTPUT_NAME _bagscan C_STANDARD 11 C_EXTENSIONS OFF)
  target_include_directories(shmtf_bagscan PRIVATE ${CORE} ${CMAKE_CURRENT_SOURCE_DIR}/shmtf/include)
  target_compile_options(shmtf_bagscan PRIVATE ${SHMTF_CORE_FLAGS})
  install(TARGETS shmtf_bagscan LIBRARY DESTINATION ${PYDIR}/shmtf)

  # the writer's C take loop (setup.py's optional shmtf._rclloop): built where rcl's headers and
  # librcl are found on the prefix path (a sourced ROS 2 install, or the venv of the ROS wheels,
  # which carry no CMake configs, hence the plain search); without them the writer takes /tf in
  # Python and its log says so (docs/writer.md)
  find_path(SHMTF_RCL_INCLUDE_ROOT NAMES rcl/rcl/rcl.h)
  find_library(SHMTF_LIBRCL rcl)
  find_library(SHMTF_LIBRMW rmw)
  find_library(SHMTF_LIBRCUTILS rcutils)
  if(SHMTF_RCL_INCLUDE_ROOT AND SHMTF_LIBRCL AND SHMTF_LIBRMW AND SHMTF_LIBRCUTILS
     AND NOT DEFINED ENV{SHMTF_NO_RCLLOOP})
    # ROS 2 (Humble and later) installs each package's headers in include/<package>/
    file(GLOB SHMTF_RCL_PKG_INCLUDES LIST_DIRECTORIES true "${SHMTF_RCL_INCLUDE_ROOT}/*")
    list(FILTER SHMTF_RCL_PKG_INCLUDES EXCLUDE REGEX "/python[^/]*$")
    Python3_add_library(shmtf_rclloop MODULE WITH_SOABI ${CORE}/rclloop.c)
    set_target_properties(shmtf_rclloop PROPERTIES OUTPUT_NAME _rclloop C_STANDARD 11 C_EXTENSIONS OFF)
    target_include_directories(shmtf_rclloop PRIVATE ${CORE} ${SHMTF_RCL_PKG_INCLUDES})
    target_compile_options(shmtf_rclloop PRIVATE ${SHMTF_CORE_FLAGS} -Wno-unused-parameter)
    target_link_libraries(shmtf_rclloop PRIVATE ${SHMTF_LIBRCL} ${SHMTF_LIBRMW} ${SHMTF_LIBRCUTILS})
    get_filename_component(SHMTF_RCL_LIBDIR ${SHMTF_LIBRCL} DIRECTORY)
    set_target_properties(shmtf_rclloop PROPERTIES INSTALL_RPATH ${SHMTF_RCL_LIBDIR})
    install(TARGETS shmtf_rclloop LIBRARY DESTINATION ${PYDIR}/shmtf)
    message(STATUS "shmtf: building the C take loop (shmtf._rclloop) against ${SHMTF_LIBRCL}")
  else()
    message(STATUS "shmtf: rcl not found: no C take loop (the writer takes /tf in Python)")
  endif()

  # the modules, laid out as pyproject.toml's package-dir maps them
  install(DIRECTORY shmtf/ DESTINATION ${PYDIR}/shmtf
    FILES_MATCHING PATTERN "*.py" PATTERN "*.pyi" PATTERN "py.typed"
    PATTERN "core" EXCLUDE PATTERN "include" EXCLUDE PATTERN "__pycache__" EXCLUDE)
  foreach(pair "reader;reader" "writer;writer" "tools/dump;tools/dump")
    list(GET pair 0 src)
    list(GET pair 1 dst)
    install(DIRECTORY ${src}/ DESTINATION ${PYDIR}/shmtf/${dst}
      FILES_MATCHING PATTERN "*.py" PATTERN "__pycache__" EXCLUDE)
  endforeach()
  install(FILES tools/__init__.py tools/demo.py tools/simrobot.py tools/procs.py tools/shmclean.py
    DESTINATION ${PYDIR}/shmtf/tools)

  # console scripts: bin/ for the shell, lib/shmtf/ for `ros2 run shmtf ...`
  # (the same entry points as pyproject.toml's [project.scripts])
  foreach(entry "shmtf-writer;shmtf_writer;shmtf.writer.main;main"
                "shmtf-dump;shmtf_dump;shmtf.tools.dump;main")
    list(GET entry 0 script)
    list(GET entry 1 ros_name)
    list(GET entry 2 SHMTF_ENTRY_MODULE)
    list(GET entry 3 SHMTF_ENTRY_FUNCTION)
    set(SHMTF_ENTRY_SCRIPT ${script})
    configure_file(cmake/entry_point.py.in ${CMAKE_CURRENT_BINARY_DIR}/scripts/${script} @ONLY)
    install(PROGRAMS ${CMAKE_CURRENT_BINARY_DIR}/scripts/${script} DESTINATION bin)
    install(PROGRAMS ${CMAKE_CURRENT_BINARY_DIR}/scripts/${script} DESTINATION lib/shmtf
      RENAME ${ros_name})
  endforeach()
endif()

install(DIRECTORY launch/ DESTINATION share/shmtf/launch)

# ---------------------------------------------------------------- find_package(shmtf)
if(ament_cmake_FOUND)
  # ament writes share/shmtf/cmake/shmtfConfig.cmake, which includes the exported targets
  ament_export_targets(shmtfTargets HAS_LIBRARY_TARGET)
  ament_package()
else()
  include(CMakePackageConfigHelpers)
  install(EXPORT shmtfTargets NAMESPACE shmtf:: DESTINATION share/shmtf/cmake)
  configure_package_config_file(cmake/shmtfConfig.cmake.in
    ${CMAKE_CURRENT_BINARY_DIR}/shmtfConfig.cmake INSTALL_DESTINATION share/shmtf/cmake)
  write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/shmtfConfigVersion.cmake
    COMPATIBILITY SameMinorVersion)
  install(FILES ${CMAKE_CURRENT_BINARY_DIR}/shmtfConfig.cmake
    ${CMAKE_CURRENT_BINARY_DIR}/shmtfConfigVersion.cmake DESTINATION share/shmtf/cmake)
  install(FILES package.xml DESTINATION share/shmtf)
endif()
