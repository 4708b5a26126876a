cmake_minimum_required(VERSION 3.16)
project(transfusion_pose)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

set(ROS_DEPS
  roscpp nodelet pluginlib std_msgs sensor_msgs geometry_msgs visualization_msgs diagnostic_msgs
  diagnostic_updater image_transport message_filters cv_bridge image_geometry
  camera_calibration_parsers tf2 tf2_ros tf2_eigen tf2_geometry_msgs tf2_msgs dynamic_reconfigure)

find_package(catkin REQUIRED COMPONENTS ${ROS_DEPS} message_generation)
find_package(Eigen3 REQUIRED)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs calib3d)
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(Torch REQUIRED)

catkin_python_setup()

add_message_files(FILES Keypoints2D.msg Skeleton3D.msg)
generate_messages(DEPENDENCIES std_msgs sensor_msgs geometry_msgs)
# The run-time tunable parameters of the two nodelets; their defaults come from the C++ option
# structs through cfg/parameters.py (README "Parameters").
generate_dynamic_reconfigure_options(cfg/PairFusion.cfg cfg/Triangulation.cfg)

catkin_package(
  INCLUDE_DIRS include
  LIBRARIES transfusion_pose_core transfusion_pose_nodelets
  CATKIN_DEPENDS ${ROS_DEPS} message_runtime
  DEPENDS OpenCV)

set(TP_WARNINGS -Wall -Wextra -Wpedantic)

# ROS-free core: geometry, crops, GPE rays, network runner, decoding,
# triangulation, skeleton, rig files, pipeline. Deliberately without catkin include dirs.
file(GLOB TP_CORE_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/core/*.cpp)
add_library(transfusion_pose_core ${TP_CORE_SOURCES})
target_include_directories(transfusion_pose_core PUBLIC ${PROJECT_SOURCE_DIR}/include)
target_include_directories(transfusion_pose_core SYSTEM PUBLIC ${EIGEN3_INCLUDE_DIR}
                           ${OpenCV_INCLUDE_DIRS} ${TORCH_INCLUDE_DIRS})
target_compile_options(transfusion_pose_core PRIVATE ${TP_WARNINGS})
target_link_libraries(transfusion_pose_core ${OpenCV_LIBS} ${TORCH_LIBRARIES} yaml-cpp
                      nlohmann_json::nlohmann_json)

# Nodelets: thin ROS adapters over the core, one class per file.
file(GLOB TP_NODELET_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/nodelets/*.cpp)
if(TP_NODELET_SOURCES)
  add_library(transfusion_pose_nodelets ${TP_NODELET_SOURCES})
  target_include_directories(transfusion_pose_nodelets PUBLIC ${PROJECT_SOURCE_DIR}/include)
  target_include_directories(transfusion_pose_nodelets SYSTEM PUBLIC ${catkin_INCLUDE_DIRS})
  target_compile_options(transfusion_pose_nodelets PRIVATE ${TP_WARNINGS})
  target_link_libraries(transfusion_pose_nodelets transfusion_pose_core ${catkin_LIBRARIES})
  add_dependencies(transfusion_pose_nodelets ${PROJECT_NAME}_generate_messages_cpp
                   ${PROJECT_NAME}_gencfg ${catkin_EXPORTED_TARGETS})
endif()

# Command-line tools (offline_pipeline, benchmark_network, ...): one executable per file, in the
# devel lib dir so `rosrun transfusion_pose <tool>` finds them. rosrun skips every path under
# <package>/build/, so with scripts/setup.sh's in-tree devel space (build/devel) the tools are
# also linked from <package>/bin/ (git-ignored); a catkin workspace needs no link.
string(FIND "${CATKIN_DEVEL_PREFIX}/" "${PROJECT_SOURCE_DIR}/build/" TP_DEVEL_IN_TREE)
file(GLOB TP_TOOL_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/tools/*.cpp)
foreach(tool_source ${TP_TOOL_SOURCES})
  get_filename_component(tool ${tool_source} NAME_WE)
  add_executable(${tool} ${tool_source})
  target_compile_options(${tool} PRIVATE ${TP_WARNINGS})
  target_compile_definitions(${tool} PRIVATE
                             TRANSFUSION_POSE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  target_link_libraries(${tool} transfusion_pose_core)
  set_target_properties(${tool} PROPERTIES RUNTIME_OUTPUT_DIRECTORY
                        ${CATKIN_DEVEL_PREFIX}/${CATKIN_PACKAGE_BIN_DESTINATION})
  install(TARGETS ${tool} RUNTIME DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})
  if(TP_DEVEL_IN_TREE EQUAL 0)
    add_custom_command(TARGET ${tool} POST_BUILD
                       COMMAND ${CMAKE_COMMAND} -E make_directory ${PROJECT_SOURCE_DIR}/bin
                       COMMAND ${CMAKE_COMMAND} -E create_symlink $<TARGET_FILE:${tool}>
                               ${PROJECT_SOURCE_DIR}/bin/${tool})
  endif()
endforeach()

if(CATKIN_ENABLE_TESTING)
  # Fixtures of the gtests that need exported models, written at build time by the Python package
  # (so no gtest runs Python): test_network's parity fixture (a seeded export of both graphs, its
  # inputs and PyTorch eager's heatmaps), test_pipeline's seeded world- and pair-frame exports.
  set(TP_FIXTURES ${CMAKE_BINARY_DIR}/test_fixtures)
  file(MAKE_DIRECTORY ${TP_FIXTURES})
  file(GLOB TP_PY_PACKAGE CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/transfusion_pose/*.py)
  set(TP_PY ${CMAKE_COMMAND} -E env PYTHONPATH=${PROJECT_SOURCE_DIR}/src MALLOC_MMAP_MAX_=0
      MALLOC_TRIM_THRESHOLD_=4294967295 ${PYTHON_EXECUTABLE})
  set(TP_FIXTURE_OUTPUTS)
  foreach(graph fast reference)
    set(out ${TP_FIXTURES}/network/${graph})
    add_custom_command(
      OUTPUT ${out}/fixture.json
      COMMAND ${TP_PY} -m transfusion_pose.benchmark_eager --write-fixture ${out} --graph ${graph}
              --image-size 64 --seed 3 > ${TP_FIXTURES}/network_${graph}.log 2>&1
      WORKING_DIRECTORY ${TP_FIXTURES}
      DEPENDS ${TP_PY_PACKAGE}
      COMMENT "test fixture: network parity (${graph} graph)")
    list(APPEND TP_FIXTURE_OUTPUTS ${out}/fixture.json)
  endforeach()
  set(TP_GPE_FRAME_world "")  # the exporter's default
  set(TP_GPE_FRAME_pair --gpe-frame pair)
  foreach(frame world pair)
    set(out ${TP_FIXTURES}/pipeline/${frame}.pt)
    add_custom_command(
      OUTPUT ${out}
      COMMAND ${CMAKE_COMMAND} -E make_directory ${TP_FIXTURES}/pipeline
      COMMAND ${TP_PY} ${PROJECT_SOURCE_DIR}/scripts/export_model.py --image-size 64 --seed 5
              ${TP_GPE_FRAME_${frame}} --out ${out} > ${TP_FIXTURES}/pipeline_${frame}.log 2>&1
      WORKING_DIRECTORY ${TP_FIXTURES}
      DEPENDS ${TP_PY_PACKAGE} ${PROJECT_SOURCE_DIR}/scripts/export_model.py
      COMMENT "test fixture: pipeline export (${frame} GPE frame)")
    list(APPEND TP_FIXTURE_OUTPUTS ${out})
  endforeach()
  add_custom_target(${PROJECT_NAME}_test_fixtures DEPENDS ${TP_FIXTURE_OUTPUTS})

  # gtests of the core, one per file.
  file(GLOB TP_CORE_TESTS CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/test/core/test_*.cpp)
  foreach(test_source ${TP_CORE_TESTS})
    get_filename_component(test_name ${test_source} NAME_WE)
    catkin_add_gtest(${test_name} ${test_source})
    if(TARGET ${test_name})
      target_compile_options(${test_name} PRIVATE ${TP_WARNINGS})
      target_compile_definitions(${test_name} PRIVATE
                                 TRANSFUSION_POSE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                                 TRANSFUSION_POSE_TEST_FIXTURES="${TP_FIXTURES}")
      target_include_directories(${test_name} PRIVATE ${PROJECT_SOURCE_DIR}/src/tools)  # raw_floats.h
      # gtest_main: the test files hold only TESTs.
      target_link_libraries(${test_name} transfusion_pose_core gtest_main)
      add_dependencies(${test_name} ${PROJECT_NAME}_test_fixtures)
      # Freed tensor memory stays resident, as in the tools and the launch file's manager.
      set_tests_properties(_ctest_${PROJECT_NAME}_gtest_${test_name} PROPERTIES ENVIRONMENT
                           "MALLOC_MMAP_MAX_=0;MALLOC_TRIM_THRESHOLD_=4294967295")
    endif()
  endforeach()

  # Python tests (pytest), one ctest per file; scripts/test.sh sources the devel space first.
  file(GLOB TP_PY_TESTS CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/test/python/test_*.py)
  foreach(test_source ${TP_PY_TESTS})
    get_filename_component(test_name ${test_source} NAME_WE)
    add_test(NAME python_${test_name}
             COMMAND /usr/bin/python3 -m pytest -q -p no:cacheprovider
                     --junitxml=${CATKIN_TEST_RESULTS_DIR}/${PROJECT_NAME}/pytest-${test_name}.xml
                     ${test_source}
             WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
    set_tests_properties(python_${test_name} PROPERTIES ENVIRONMENT
      "MALLOC_MMAP_MAX_=0;MALLOC_TRIM_THRESHOLD_=4294967295;TRANSFUSION_POSE_BUILD_DIR=${CMAKE_BINARY_DIR};PYTHONPATH=${CATKIN_DEVEL_PREFIX}/${CATKIN_GLOBAL_PYTHON_DESTINATION}:${PROJECT_SOURCE_DIR}/src")
  endforeach()

  # rostests of the live graph. Their data is written into the build tree by test/ros/prepare.sh
  # (a no-op when its inputs are unchanged), as part of `make tests` and of each rostest's
  # run_tests target, so `catkin_make run_tests` works in a workspace; the devel space's env hook
  # tells the tests where it is (env-hooks/).
  find_package(rostest REQUIRED)
  set(TP_TEST_DATA ${PROJECT_BINARY_DIR}/test_data)
  catkin_add_env_hooks(50.transfusion_pose_test_data SHELLS sh
                       DIRECTORY ${PROJECT_SOURCE_DIR}/env-hooks SKIP_INSTALL)
  add_custom_target(${PROJECT_NAME}_test_data
    COMMAND ${CMAKE_COMMAND} -E env
            PYTHONPATH=${CATKIN_DEVEL_PREFIX}/${CATKIN_GLOBAL_PYTHON_DESTINATION}:${PROJECT_SOURCE_DIR}/src
            bash ${PROJECT_SOURCE_DIR}/test/ros/prepare.sh ${TP_TEST_DATA}
    COMMENT "rostest data (test/ros/prepare.sh)")
  add_dependencies(${PROJECT_NAME}_test_data ${PROJECT_NAME}_generate_messages_py)
  if(TARGET tests)
    add_dependencies(tests ${PROJECT_NAME}_test_data)
  endif()
  file(GLOB TP_ROSTESTS CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/test/ros/*.test)
  foreach(rostest_file ${TP_ROSTESTS})
    add_rostest(${rostest_file} DEPENDENCIES transfusion_pose_nodelets ${PROJECT_NAME}_test_data)
  endforeach()
  # The graph over three network namespaces (launch/pair_host.launch, triangulation_host.launch);
  # skipped (77) where namespaces cannot be made.
  add_test(NAME multi_host_netns
           COMMAND bash ${PROJECT_SOURCE_DIR}/test/ros/multi_host_netns.sh ${CMAKE_BINARY_DIR})
  set_tests_properties(multi_host_netns PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 240)
endif()

install(TARGETS transfusion_pose_core
        ARCHIVE DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION}
        LIBRARY DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION})
if(TARGET transfusion_pose_nodelets)
  install(TARGETS transfusion_pose_nodelets
          ARCHIVE DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION}
          LIBRARY DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION})
endif()
install(DIRECTORY include/${PROJECT_NAME}/ DESTINATION ${CATKIN_PACKAGE_INCLUDE_DESTINATION})
install(FILES nodelet_plugins.xml DESTINATION ${CATKIN_PACKAGE_SHARE_DESTINATION})
install(DIRECTORY launch config DESTINATION ${CATKIN_PACKAGE_SHARE_DESTINATION})
if(EXISTS ${PROJECT_SOURCE_DIR}/models)
  install(DIRECTORY models DESTINATION ${CATKIN_PACKAGE_SHARE_DESTINATION})
endif()
file(GLOB TP_PY_SCRIPTS ${PROJECT_SOURCE_DIR}/scripts/*.py)
if(TP_PY_SCRIPTS)
  catkin_install_python(PROGRAMS ${TP_PY_SCRIPTS} DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})
endif()
