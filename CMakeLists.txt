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
option(SHMTF_AMENT_INDEX "Register the package in the ament index where ament_cmake is found" ON)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(ament_cmake QUIET)
include(GNUInstallDirs)
set(CMAKE_INSTALL_LIBDIR lib)  # ROS 2 installs libraries in lib/, not lib/<multiarch>

set(CORE ${CMAKE_CURRENT_SOURCE_DIR}/shmtf/core)
# The reading core: what libshmtf and the Python extension share (setup.py lists the same).
set(SHMTF_READER_SOURCES
  ${CORE}/text.c ${CORE}/names.c ${CORE}/query.c ${CORE}/segment.c ${CORE}/lookup.c ${CORE}/batch.c
  ${CORE}/liveness.c ${CORE}/wait.c ${CORE}/overlay.c ${CORE}/trust.c)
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

# The ROS message types shmtf/buffer.hpp takes and returns where their headers are found
# (geometry_msgs::msg::TransformStamped, sensor_msgs::msg::PointCloud2): shmtf::shmtf carries
# their header-only C++ targets, so a consumer that links it needs nothing else. They are looked
# for only with AMENT_PREFIX_PATH set: the message packages find their type supports through the
# ament index, which only that variable names, and fail the configure step without it.
option(SHMTF_ROS_MESSAGES "Carry geometry_msgs' and sensor_msgs' C++ headers in shmtf::shmtf" ON)
set(SHMTF_MESSAGE_PACKAGES)
if(SHMTF_ROS_MESSAGES AND DEFINED ENV{AMENT_PREFIX_PATH})
  foreach(pkg geometry_msgs sensor_msgs)
    find_package(${pkg} QUIET)
    if(${pkg}_FOUND AND TARGET ${pkg}::${pkg}__rosidl_generator_cpp)
      target_link_libraries(shmtf INTERFACE ${pkg}::${pkg}__rosidl_generator_cpp)
      list(APPEND SHMTF_MESSAGE_PACKAGES ${pkg})
    endif()
  endforeach()
endif()
if(SHMTF_MESSAGE_PACKAGES)
  message(STATUS "shmtf: shmtf::shmtf carries the C++ message headers of ${SHMTF_MESSAGE_PACKAGES}")
elseif(SHMTF_ROS_MESSAGES AND NOT DEFINED ENV{AMENT_PREFIX_PATH})
  message(STATUS "shmtf: AMENT_PREFIX_PATH is not set: shmtf::shmtf carries no ROS message headers "
    "(shmtf/buffer.hpp then returns its own shmtf::TransformStamped)")
endif()

# The include directories of a target and of everything it links, for shmtf.pc's Cflags.
function(shmtf_collect_includes target out)
  set(dirs)
  get_target_property(inc ${target} INTERFACE_INCLUDE_DIRECTORIES)
  if(inc)
    list(APPEND dirs ${inc})
  endif()
  get_target_property(deps ${target} INTERFACE_LINK_LIBRARIES)
  foreach(dep IN LISTS deps)
    if(TARGET ${dep})
      shmtf_collect_includes(${dep} sub)
      list(APPEND dirs ${sub})
    endif()
  endforeach()
  list(REMOVE_DUPLICATES dirs)
  set(${out} ${dirs} PARENT_SCOPE)
endfunction()

install(TARGETS shmtf EXPORT shmtfTargets
  LIBRARY DESTINATION lib ARCHIVE DESTINATION lib RUNTIME DESTINATION bin
  INCLUDES DESTINATION include/shmtf)
install(DIRECTORY shmtf/include/ DESTINATION include/shmtf)

set(PKGCONFIG_PREFIX "${CMAKE_INSTALL_PREFIX}")
set(message_dirs)
foreach(pkg IN LISTS SHMTF_MESSAGE_PACKAGES)
  shmtf_collect_includes(${pkg}::${pkg}__rosidl_generator_cpp dirs)
  list(APPEND message_dirs ${dirs})
endforeach()
list(REMOVE_DUPLICATES message_dirs)
list(FILTER message_dirs EXCLUDE REGEX "^\\$<")  # generator expressions: none in ROS' exports
list(TRANSFORM message_dirs PREPEND "-I")
list(JOIN message_dirs " " PKGCONFIG_MESSAGE_CFLAGS)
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
    ${CORE}/module.c ${CORE}/py_args.c ${CORE}/py_transform.c ${CORE}/py_reader.c
    ${CORE}/py_reader_lookup.c ${CORE}/py_reader_inspect.c ${CORE}/py_overlay.c ${CORE}/py_buffercore.c
    ${CORE}/py_bufferbase.c ${CORE}/py_writer.c ${CORE}/py_trust.c
    ${SHMTF_READER_SOURCES} ${CORE}/store.c ${CORE}/cdr.c ${CORE}/ingest.c)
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
    Python3_add_library(shmtf_rclloop MODULE WITH_SOABI ${CORE}/rclloop.c ${CORE}/rclloop_take.c
      ${CORE}/rclloop_publishers.c ${CORE}/rclloop_rejects.c)
    set_target_properties(shmtf_rclloop PROPERTIES OUTPUT_NAME _rclloop C_STANDARD 11 C_EXTENSIONS OFF)
    target_include_directories(shmtf_rclloop PRIVATE ${CORE} ${SHMTF_RCL_PKG_INCLUDES})
    target_compile_options(shmtf_rclloop PRIVATE ${SHMTF_CORE_FLAGS} -Wno-unused-parameter)
    target_link_libraries(shmtf_rclloop PRIVATE ${SHMTF_LIBRCL} ${SHMTF_LIBRMW} ${SHMTF_LIBRCUTILS})
    get_filename_component(SHMTF_RCL_LIBDIR ${SHMTF_LIBRCL} DIRECTORY)
    set_target_properties(shmtf_rclloop PROPERTIES INSTALL_RPATH ${SHMTF_RCL_LIBDIR})
    install(TARGETS shmtf_rclloop LIBRARY DESTINATION ${PYDIR}/shmtf)
    message(STATUS "shmtf: building the C take loop (shmtf._rclloop) against ${SHMTF_LIBRCL}")
  elseif(DEFINED ENV{SHMTF_NO_RCLLOOP})
    message(STATUS "shmtf: SHMTF_NO_RCLLOOP is set: no C take loop (the writer takes /tf in Python)")
  else()
    message(WARNING "shmtf: rcl not found (rcl/rcl/rcl.h, librcl, librmw, librcutils on "
      "CMAKE_PREFIX_PATH): shmtf._rclloop, the writer's C take loop, is not built, and the "
      "writer will take /tf in Python at several times the CPU. With the ROS 2 wheels: "
      "export AMENT_PREFIX_PATH=$VIRTUAL_ENV CMAKE_PREFIX_PATH=$VIRTUAL_ENV (docs/ros.md).")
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
if(ament_cmake_FOUND AND SHMTF_AMENT_INDEX)
  # ament writes share/shmtf/cmake/shmtfConfig.cmake, which includes the exported targets
  ament_export_targets(shmtfTargets HAS_LIBRARY_TARGET)
  if(SHMTF_MESSAGE_PACKAGES)  # find_package(shmtf) finds the message packages shmtf::shmtf links
    ament_export_dependencies(${SHMTF_MESSAGE_PACKAGES})
  endif()
  ament_package()
else()
  include(CMakePackageConfigHelpers)
  set(SHMTF_CONFIG_DEPENDENCIES "")
  foreach(pkg IN LISTS SHMTF_MESSAGE_PACKAGES)
    string(APPEND SHMTF_CONFIG_DEPENDENCIES "find_dependency(${pkg})\n")
  endforeach()
  install(EXPORT shmtfTargets NAMESPACE shmtf:: DESTINATION share/shmtf/cmake)
  configure_package_config_file(cmake/shmtfConfig.cmake.in
    ${CMAKE_CURRENT_BINARY_DIR}/shmtfConfig.cmake INSTALL_DESTINATION share/shmtf/cmake)
  write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/shmtfConfigVersion.cmake
    COMPATIBILITY SameMinorVersion)
  install(FILES ${CMAKE_CURRENT_BINARY_DIR}/shmtfConfig.cmake
    ${CMAKE_CURRENT_BINARY_DIR}/shmtfConfigVersion.cmake DESTINATION share/shmtf/cmake)
  install(FILES package.xml DESTINATION share/shmtf)
endif()
