# dh_vlm build: ROS-free core library -> ROS glue library (nodelets) -> command-line tools.
# Sources are collected per folder (one target per folder) so that new files in
# src/core, src/ros, src/tools and test/ need no edit here.
cmake_minimum_required(VERSION 3.16)
project(dh_vlm)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
# Our own targets only; third-party headers come in as SYSTEM includes.
set(DH_VLM_WARNINGS -Wall -Wextra -Werror)

find_package(catkin REQUIRED COMPONENTS
  roscpp nodelet pluginlib std_msgs geometry_msgs sensor_msgs nav_msgs visualization_msgs
  tf2 tf2_ros tf2_eigen tf2_geometry_msgs rosbag cv_bridge pcl_conversions message_filters
  message_generation)
find_package(Torch REQUIRED)
find_package(PCL REQUIRED COMPONENTS common io)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(nlohmann_json REQUIRED)
find_package(yaml-cpp REQUIRED)
# at::parallel_for is a header template whose OpenMP pragma only takes effect in code built
# with OpenMP: without it every kernel of ours that splits work across threads runs on one.
find_package(OpenMP REQUIRED)
find_package(Eigen3 REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(PCRE2 REQUIRED libpcre2-8)

add_message_files(DIRECTORY msg)
generate_messages(DEPENDENCIES std_msgs geometry_msgs)

catkin_package(
  INCLUDE_DIRS include
  LIBRARIES dh_vlm_core dh_vlm_ros
  CATKIN_DEPENDS roscpp nodelet std_msgs geometry_msgs sensor_msgs nav_msgs visualization_msgs
                 tf2 tf2_ros message_runtime)

# ---------------------------------------------------------------- core (no ROS)
file(GLOB_RECURSE DH_VLM_CORE_SOURCES CONFIGURE_DEPENDS src/core/*.cpp)
add_library(dh_vlm_core SHARED ${DH_VLM_CORE_SOURCES})
target_include_directories(dh_vlm_core PUBLIC include)
target_include_directories(dh_vlm_core SYSTEM PUBLIC
  ${TORCH_INCLUDE_DIRS} ${PCL_INCLUDE_DIRS} ${OpenCV_INCLUDE_DIRS} ${EIGEN3_INCLUDE_DIR} ${PCRE2_INCLUDE_DIRS})
target_compile_definitions(dh_vlm_core PUBLIC ${PCL_DEFINITIONS})
target_compile_options(dh_vlm_core PRIVATE ${DH_VLM_WARNINGS})
target_link_libraries(dh_vlm_core PUBLIC
  ${TORCH_LIBRARIES} ${PCL_LIBRARIES} ${OpenCV_LIBS} nlohmann_json::nlohmann_json ${PCRE2_LIBRARIES} yaml-cpp OpenMP::OpenMP_CXX)
set_target_properties(dh_vlm_core PROPERTIES POSITION_INDEPENDENT_CODE ON)
# ICU: NFC normalization for the tokenizer (Qwen2's tokenizer.json asks for NFC).
pkg_check_modules(ICU REQUIRED icu-uc)
target_include_directories(dh_vlm_core SYSTEM PRIVATE ${ICU_INCLUDE_DIRS})
target_link_libraries(dh_vlm_core PRIVATE ${ICU_LIBRARIES})

# ---------------------------------------------------------------- ROS glue + nodelets
file(GLOB_RECURSE DH_VLM_ROS_SOURCES CONFIGURE_DEPENDS src/ros/*.cpp)
add_library(dh_vlm_ros SHARED ${DH_VLM_ROS_SOURCES} src/ros_version.cpp)
target_include_directories(dh_vlm_ros PUBLIC include)
target_include_directories(dh_vlm_ros SYSTEM PUBLIC ${catkin_INCLUDE_DIRS})
target_compile_options(dh_vlm_ros PRIVATE ${DH_VLM_WARNINGS})
target_link_libraries(dh_vlm_ros PUBLIC dh_vlm_core ${catkin_LIBRARIES})
add_dependencies(dh_vlm_ros ${PROJECT_NAME}_generate_messages_cpp ${catkin_EXPORTED_TARGETS})

# ---------------------------------------------------------------- tools: src/tools/NAME.cpp -> NAME
file(GLOB DH_VLM_TOOL_SOURCES CONFIGURE_DEPENDS src/tools/*.cpp)
set(DH_VLM_TOOLS "")
foreach(src ${DH_VLM_TOOL_SOURCES})
  get_filename_component(tool ${src} NAME_WE)
  add_executable(${tool} ${src})
  target_compile_options(${tool} PRIVATE ${DH_VLM_WARNINGS})
  target_link_libraries(${tool} dh_vlm_ros dh_vlm_core)
  list(APPEND DH_VLM_TOOLS ${tool})
endforeach()

# ---------------------------------------------------------------- install (colcon has no devel space)
install(TARGETS dh_vlm_core dh_vlm_ros
  ARCHIVE DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION}
  LIBRARY DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION}
  RUNTIME DESTINATION ${CATKIN_GLOBAL_BIN_DESTINATION})
if(DH_VLM_TOOLS)
  install(TARGETS ${DH_VLM_TOOLS} RUNTIME DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})
endif()
install(DIRECTORY include/dh_vlm/ DESTINATION ${CATKIN_PACKAGE_INCLUDE_DESTINATION})
install(FILES nodelet_plugins.xml DESTINATION ${CATKIN_PACKAGE_SHARE_DESTINATION})
foreach(dir launch config rviz models)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir})
    install(DIRECTORY ${dir} DESTINATION ${CATKIN_PACKAGE_SHARE_DESTINATION})
  endif()
endforeach()
file(GLOB DH_VLM_SCRIPTS CONFIGURE_DEPENDS scripts/*)
install(PROGRAMS ${DH_VLM_SCRIPTS} DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})

# ---------------------------------------------------------------- tests
if(CATKIN_ENABLE_TESTING)
  set(DH_VLM_TEST_DATA_DIR ${CMAKE_CURRENT_SOURCE_DIR}/test/data)
  # Plain gtest on the core: test/core/NAME_test.cpp -> NAME_test, no roscore.
  file(GLOB DH_VLM_CORE_TESTS CONFIGURE_DEPENDS test/core/*_test.cpp)
  foreach(src ${DH_VLM_CORE_TESTS})
    get_filename_component(name ${src} NAME_WE)
    catkin_add_gtest(${name} ${src} WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
    target_compile_options(${name} PRIVATE ${DH_VLM_WARNINGS})
    target_compile_definitions(${name} PRIVATE DH_VLM_TEST_DATA_DIR="${DH_VLM_TEST_DATA_DIR}")
    target_link_libraries(${name} dh_vlm_core gtest_main)
  endforeach()

  # ROS-level tests: test/ros/NAME.test (+ optional NAME_node.cpp gtest executable it starts).
  find_package(rostest REQUIRED)
  file(GLOB DH_VLM_ROS_TEST_NODES CONFIGURE_DEPENDS test/ros/*_node.cpp)
  foreach(src ${DH_VLM_ROS_TEST_NODES})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} EXCLUDE_FROM_ALL ${src})
    target_compile_options(${name} PRIVATE ${DH_VLM_WARNINGS})
    target_compile_definitions(${name} PRIVATE DH_VLM_TEST_DATA_DIR="${DH_VLM_TEST_DATA_DIR}")
    target_link_libraries(${name} dh_vlm_ros dh_vlm_core ${GTEST_LIBRARIES} gtest)
    add_dependencies(tests ${name})
  endforeach()
  file(GLOB DH_VLM_ROSTESTS CONFIGURE_DEPENDS test/ros/*.test)
  foreach(t ${DH_VLM_ROSTESTS})
    add_rostest(${t})
  endforeach()

  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/launch)
    find_package(roslaunch REQUIRED)
    # Launch files may declare required args (play_dairv2x.launch: bag); give them values so
    # that the check resolves every substitution instead of stopping at the first unset arg.
    roslaunch_add_file_check(launch USE_TEST_DEPENDENCIES bag:=check.bag)
  endif()
endif()
