# dh_vlm build: ROS-free core libraries (src/core/NAME -> dh_vlm_NAME) -> ROS glue libraries and
# nodelets -> command-line tools. Sources are collected per folder (one target per folder), so
# that a new file in an existing src/core/NAME, src/ros, src/ros/cooperative, src/nodelets or
# test/ folder needs no edit here; a new tool needs its DH_VLM_TOOL_LIBS_NAME entry below, a new
# core library folder its dh_vlm_core_library() call.
cmake_minimum_required(VERSION 3.16)
project(dh_vlm)

# Rebuilds after a branch switch or in a second checkout reuse earlier objects when ccache is
# installed (scripts/setup.sh installs it; CCACHE_BASEDIR lets checkouts share one cache).
find_program(DH_VLM_CCACHE ccache)
if(DH_VLM_CCACHE AND NOT CMAKE_CXX_COMPILER_LAUNCHER)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${DH_VLM_CCACHE})
  set(CMAKE_C_COMPILER_LAUNCHER ${DH_VLM_CCACHE})
endif()

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
# Our own targets only; third-party headers come in as SYSTEM includes.
set(DH_VLM_WARNINGS -Wall -Wextra -Werror)

find_package(catkin REQUIRED COMPONENTS
  roscpp std_msgs geometry_msgs sensor_msgs nav_msgs visualization_msgs tf2 tf2_ros tf2_eigen rosbag
  cv_bridge message_filters nodelet pluginlib message_generation roslib topic_tools dynamic_reconfigure diagnostic_updater
  diagnostic_msgs)
find_package(Torch REQUIRED)
find_package(PCL REQUIRED COMPONENTS common io)
# The readers link common + io only; the perception library adds its components privately.
set(DH_VLM_PCL_IO_LIBRARIES ${PCL_LIBRARIES})
find_package(PCL REQUIRED COMPONENTS common io filters segmentation search kdtree)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(nlohmann_json REQUIRED)
find_package(yaml-cpp REQUIRED)
# at::parallel_for is a header template whose OpenMP pragma only takes effect in code built
# with OpenMP: without it every kernel of ours that splits work across threads runs on one.
find_package(OpenMP REQUIRED)
find_package(Eigen3 REQUIRED)
find_package(PkgConfig REQUIRED)
# Command-line parsing of every tool (Debian libcli11-dev, header-only).
find_package(CLI11 REQUIRED)
# SHA-256 of the DH-VLM model fingerprint (libcrypto only; Debian libssl-dev).
find_package(OpenSSL REQUIRED COMPONENTS Crypto)
pkg_check_modules(PCRE2 REQUIRED libpcre2-8)

add_message_files(DIRECTORY msg)
generate_messages(DEPENDENCIES std_msgs geometry_msgs)
# Run-time settings of the V2X channel nodelet (rqt_reconfigure).
generate_dynamic_reconfigure_options(cfg/V2xChannel.cfg)

catkin_package(
  INCLUDE_DIRS include
  LIBRARIES dh_vlm_common dh_vlm_data dh_vlm_sim dh_vlm_text dh_vlm_nn dh_vlm_perception dh_vlm_fusion dh_vlm_dataset
            dh_vlm_model dh_vlm_training dh_vlm_evaluation dh_vlm_v2x dh_vlm_cooperative dh_vlm_ros dh_vlm_nodelets
            dh_vlm_ros_cooperative dh_vlm_cooperative_nodelets
  CATKIN_DEPENDS roscpp std_msgs geometry_msgs sensor_msgs nav_msgs visualization_msgs tf2 tf2_ros
                 message_filters nodelet message_runtime topic_tools dynamic_reconfigure diagnostic_updater)

# ---------------------------------------------------------------- core libraries (no ROS)
# One shared library per concern, src/core/NAME/*.cpp -> dh_vlm_NAME, dependencies in one
# direction only (docs/architecture.md): common <- data <- sim; common <- text; common <- nn;
# common <- v2x; data <- perception <- fusion <- dataset; nn, perception, text <- model;
# dataset, model <- training <- evaluation; dataset, model <- cooperative. Only dh_vlm_nn links
# libtorch (the libraries above it load it through it), so that the converter, the generator,
# the tokenizer tools, the dataset tools and dh_vlm_ros do not load it.
function(dh_vlm_core_library name)
  file(GLOB_RECURSE sources CONFIGURE_DEPENDS src/core/${name}/*.cpp)
  add_library(dh_vlm_${name} SHARED ${sources})
  target_include_directories(dh_vlm_${name} PUBLIC include)
  target_compile_options(dh_vlm_${name} PRIVATE ${DH_VLM_WARNINGS})
  set_target_properties(dh_vlm_${name} PROPERTIES POSITION_INDEPENDENT_CODE ON)
endfunction()

dh_vlm_core_library(common)

dh_vlm_core_library(data)
target_include_directories(dh_vlm_data SYSTEM PUBLIC ${PCL_INCLUDE_DIRS} ${OpenCV_INCLUDE_DIRS} ${EIGEN3_INCLUDE_DIR})
target_compile_definitions(dh_vlm_data PUBLIC ${PCL_DEFINITIONS})
target_link_libraries(dh_vlm_data PUBLIC dh_vlm_common ${DH_VLM_PCL_IO_LIBRARIES} ${OpenCV_LIBS} nlohmann_json::nlohmann_json)

dh_vlm_core_library(sim)
# yaml-cpp: the street-clutter config (config/synthesis/clutter.yaml).
target_link_libraries(dh_vlm_sim PUBLIC dh_vlm_data PRIVATE yaml-cpp)

# ICU: NFC normalization (Qwen2's tokenizer.json asks for NFC); PCRE2: the split regex.
pkg_check_modules(ICU REQUIRED icu-uc)
dh_vlm_core_library(text)
target_include_directories(dh_vlm_text SYSTEM PRIVATE ${PCRE2_INCLUDE_DIRS} ${ICU_INCLUDE_DIRS})
target_link_libraries(dh_vlm_text PUBLIC dh_vlm_common nlohmann_json::nlohmann_json PRIVATE ${PCRE2_LIBRARIES}
                                                                                              ${ICU_LIBRARIES})

dh_vlm_core_library(nn)
target_include_directories(dh_vlm_nn SYSTEM PUBLIC ${TORCH_INCLUDE_DIRS})
target_link_libraries(dh_vlm_nn PUBLIC dh_vlm_common ${TORCH_LIBRARIES} nlohmann_json::nlohmann_json yaml-cpp
                                       OpenMP::OpenMP_CXX)

# Perception front end (assignment, tracking, LiDAR detection, agent queries): PCL filters,
# segmentation, search, kd-trees and FLANN are linked privately so that the readers do not load
# them (no perception source calls PCL: voxel grid and clustering are our own, clustering.h).
dh_vlm_core_library(perception)
target_include_directories(dh_vlm_perception SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_link_libraries(dh_vlm_perception PUBLIC dh_vlm_data PRIVATE ${PCL_FILTERS_LIBRARIES} ${PCL_SEGMENTATION_LIBRARIES}
                                                                    ${PCL_SEARCH_LIBRARIES} ${PCL_KDTREE_LIBRARIES} FLANN::FLANN)

# V2X query fusion (time compensation, alignment, matching, complement) over the perception types.
dh_vlm_core_library(fusion)
target_link_libraries(dh_vlm_fusion PUBLIC dh_vlm_perception)

# Samples, the QA set and the planning metrics over perception + fusion (no libtorch).
dh_vlm_core_library(dataset)
target_link_libraries(dh_vlm_dataset PUBLIC dh_vlm_fusion nlohmann_json::nlohmann_json)

# DH-VLM model (heads, guidance codec, prompts, infrastructure and ego models) on the engine.
dh_vlm_core_library(model)
target_link_libraries(dh_vlm_model PUBLIC dh_vlm_nn dh_vlm_perception dh_vlm_text PRIVATE OpenSSL::Crypto)

# Training and what evaluation shares with it: samples -> model inputs, the stages' losses,
# the optimiser loop with checkpoints (dataset + model).
dh_vlm_core_library(training)
target_link_libraries(dh_vlm_training PUBLIC dh_vlm_dataset dh_vlm_model)

# Open-loop planning evaluation (the modes, the schedule, metrics, bandwidth, latency, the
# activation figure) over the training library's sample -> model inputs.
dh_vlm_core_library(evaluation)
target_link_libraries(dh_vlm_evaluation PUBLIC dh_vlm_training)

# The V2X link model (loss, latency, jitter, bandwidth, byte rates) behind dh_vlm/V2xChannel.
dh_vlm_core_library(v2x)
target_link_libraries(dh_vlm_v2x PUBLIC dh_vlm_common)

# The cooperative pipeline's ROS-free parts (guidance acceptance, worker, safety check, the
# planner head on its own, ego state, sweep schedule, stream statistics): model + dataset.
dh_vlm_core_library(cooperative)
target_link_libraries(dh_vlm_cooperative PUBLIC dh_vlm_dataset dh_vlm_model)

set(DH_VLM_CORE_LIBRARIES dh_vlm_common dh_vlm_data dh_vlm_sim dh_vlm_text dh_vlm_nn dh_vlm_perception dh_vlm_fusion
                          dh_vlm_dataset dh_vlm_model dh_vlm_training dh_vlm_evaluation dh_vlm_v2x dh_vlm_cooperative)

# ---------------------------------------------------------------- ROS glue and nodelets
# src/ros/*.cpp: conversions (clouds, images, markers, maps, queries, guidance), the bag writer
# and the ROS wrappers of Perception, QueryFusion and the V2X channel, each built from
# (nh, private nh); src/nodelets/*.cpp: the nodelet shells over those wrappers
# (nodelet_plugins.xml). src/ros/cooperative and src/nodelets/cooperative: below.
file(GLOB DH_VLM_ROS_SOURCES CONFIGURE_DEPENDS src/ros/*.cpp)
add_library(dh_vlm_ros SHARED ${DH_VLM_ROS_SOURCES})
target_include_directories(dh_vlm_ros PUBLIC include)
target_include_directories(dh_vlm_ros SYSTEM PUBLIC ${catkin_INCLUDE_DIRS})
target_compile_options(dh_vlm_ros PRIVATE ${DH_VLM_WARNINGS})
target_link_libraries(dh_vlm_ros PUBLIC dh_vlm_data dh_vlm_fusion dh_vlm_dataset dh_vlm_v2x ${catkin_LIBRARIES})
add_dependencies(dh_vlm_ros ${PROJECT_NAME}_generate_messages_cpp ${PROJECT_NAME}_gencfg ${catkin_EXPORTED_TARGETS})

file(GLOB DH_VLM_NODELET_SOURCES CONFIGURE_DEPENDS src/nodelets/*.cpp)
add_library(dh_vlm_nodelets SHARED ${DH_VLM_NODELET_SOURCES})
target_compile_options(dh_vlm_nodelets PRIVATE ${DH_VLM_WARNINGS})
target_link_libraries(dh_vlm_nodelets PUBLIC dh_vlm_ros)

# The cooperative wrappers (InfraVlm, EgoVlm, Planner) and their nodelets link the model
# (libtorch): libraries of their own, so that dh_vlm_ros users (the bag converter, Perception,
# QueryFusion) do not load it.
file(GLOB DH_VLM_ROS_COOPERATIVE_SOURCES CONFIGURE_DEPENDS src/ros/cooperative/*.cpp)
add_library(dh_vlm_ros_cooperative SHARED ${DH_VLM_ROS_COOPERATIVE_SOURCES})
target_compile_options(dh_vlm_ros_cooperative PRIVATE ${DH_VLM_WARNINGS})
target_link_libraries(dh_vlm_ros_cooperative PUBLIC dh_vlm_ros dh_vlm_cooperative)
file(GLOB DH_VLM_COOPERATIVE_NODELET_SOURCES CONFIGURE_DEPENDS src/nodelets/cooperative/*.cpp)
add_library(dh_vlm_cooperative_nodelets SHARED ${DH_VLM_COOPERATIVE_NODELET_SOURCES})
target_compile_options(dh_vlm_cooperative_nodelets PRIVATE ${DH_VLM_WARNINGS})
target_link_libraries(dh_vlm_cooperative_nodelets PUBLIC dh_vlm_ros_cooperative)

# ---------------------------------------------------------------- tools: src/tools/NAME.cpp -> NAME
# Each tool links the libraries it uses and no more (the converter must not load libtorch).
set(DH_VLM_TOOL_LIBS_bench_dhvlm dh_vlm_model)
set(DH_VLM_TOOL_LIBS_dhvlm_new_model dh_vlm_model)
set(DH_VLM_TOOL_LIBS_bench_llm dh_vlm_nn)
set(DH_VLM_TOOL_LIBS_bench_ops dh_vlm_nn)
set(DH_VLM_TOOL_LIBS_bench_synthesize dh_vlm_sim)
set(DH_VLM_TOOL_LIBS_build_background dh_vlm_ros dh_vlm_perception)
set(DH_VLM_TOOL_LIBS_build_dataset dh_vlm_dataset)
set(DH_VLM_TOOL_LIBS_make_qa dh_vlm_dataset)
set(DH_VLM_TOOL_LIBS_cloud_stats dh_vlm_data)
set(DH_VLM_TOOL_LIBS_dairv2x_to_bag dh_vlm_ros)
set(DH_VLM_TOOL_LIBS_evaluate_bag dh_vlm_ros)
set(DH_VLM_TOOL_LIBS_evaluate_perception dh_vlm_fusion)
set(DH_VLM_TOOL_LIBS_evaluate_planning dh_vlm_evaluation)
set(DH_VLM_TOOL_LIBS_bench_perception dh_vlm_fusion dh_vlm_sim)
set(DH_VLM_TOOL_LIBS_llm_forward dh_vlm_nn dh_vlm_text)
set(DH_VLM_TOOL_LIBS_synthesize_spd dh_vlm_sim)
set(DH_VLM_TOOL_LIBS_tokenize dh_vlm_text)
set(DH_VLM_TOOL_LIBS_train_bpe dh_vlm_text)
set(DH_VLM_TOOL_LIBS_train_dhvlm dh_vlm_training)
set(DH_VLM_TOOL_LIBS_train_cluster_classifier dh_vlm_perception)
file(GLOB DH_VLM_TOOL_SOURCES CONFIGURE_DEPENDS src/tools/*.cpp)
set(DH_VLM_TOOLS "")
foreach(src ${DH_VLM_TOOL_SOURCES})
  get_filename_component(tool ${src} NAME_WE)
  if(NOT DEFINED DH_VLM_TOOL_LIBS_${tool})
    message(FATAL_ERROR "src/tools/${tool}.cpp: add set(DH_VLM_TOOL_LIBS_${tool} ...) to CMakeLists.txt")
  endif()
  add_executable(${tool} ${src})
  target_compile_options(${tool} PRIVATE ${DH_VLM_WARNINGS})
  target_link_libraries(${tool} ${DH_VLM_TOOL_LIBS_${tool}} CLI11::CLI11)
  list(APPEND DH_VLM_TOOLS ${tool})
endforeach()

# ---------------------------------------------------------------- install (colcon has no devel space)
install(TARGETS ${DH_VLM_CORE_LIBRARIES} dh_vlm_ros dh_vlm_nodelets dh_vlm_ros_cooperative dh_vlm_cooperative_nodelets
  ARCHIVE DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION}
  LIBRARY DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION}
  RUNTIME DESTINATION ${CATKIN_GLOBAL_BIN_DESTINATION})
if(DH_VLM_TOOLS)
  install(TARGETS ${DH_VLM_TOOLS} RUNTIME DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})
endif()
install(DIRECTORY include/dh_vlm/ DESTINATION ${CATKIN_PACKAGE_INCLUDE_DESTINATION})
install(FILES nodelet_plugins.xml DESTINATION ${CATKIN_PACKAGE_SHARE_DESTINATION})
foreach(dir launch config rviz)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir})
    install(DIRECTORY ${dir} DESTINATION ${CATKIN_PACKAGE_SHARE_DESTINATION})
  endif()
endforeach()
# The shipped default models (model::defaultModelFolder finds them under share/dh_vlm/models).
install(DIRECTORY models DESTINATION ${CATKIN_PACKAGE_SHARE_DESTINATION})
file(GLOB DH_VLM_SCRIPTS CONFIGURE_DEPENDS scripts/*)
install(PROGRAMS ${DH_VLM_SCRIPTS} DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})

# ---------------------------------------------------------------- tests
if(CATKIN_ENABLE_TESTING)
  set(DH_VLM_TEST_DATA_DIR ${CMAKE_CURRENT_SOURCE_DIR}/test/data)
  # Plain gtest on the core: test/core/LIB_NAME_test.cpp -> LIB_NAME_test, linked to dh_vlm_LIB
  # (common, data, sim, text, nn, perception, fusion, dataset, model, training, evaluation, v2x,
  # cooperative), no roscore.
  file(GLOB DH_VLM_CORE_TESTS CONFIGURE_DEPENDS test/core/*_test.cpp)
  # The dataset and training tests build their SPD roots with the synthetic generator.
  set(DH_VLM_TEST_EXTRA_LIBS_dataset dh_vlm_sim)
  set(DH_VLM_TEST_EXTRA_LIBS_training dh_vlm_sim)
  set(DH_VLM_TEST_EXTRA_LIBS_evaluation dh_vlm_sim)
  foreach(src ${DH_VLM_CORE_TESTS})
    get_filename_component(name ${src} NAME_WE)
    catkin_add_gtest(${name} ${src} WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
    target_compile_options(${name} PRIVATE ${DH_VLM_WARNINGS})
    target_compile_definitions(${name} PRIVATE DH_VLM_TEST_DATA_DIR="${DH_VLM_TEST_DATA_DIR}")
    string(REGEX MATCH "^[a-z0-9]+" lib ${name})
    if(NOT TARGET dh_vlm_${lib})
      message(FATAL_ERROR "test/core/${name}.cpp: no library dh_vlm_${lib} for its prefix")
    endif()
    target_link_libraries(${name} dh_vlm_${lib} ${DH_VLM_TEST_EXTRA_LIBS_${lib}} gtest_main)
  endforeach()
  # SidePerception is tested on sweeps that the generator's LiDAR model casts.
  target_link_libraries(perception_side_perception_test dh_vlm_sim)

  # Command-line contract of the tools (test/tools/cli_test.sh): --help lists FLAGS; added to
  # the complete, quick command line ARGS, an unknown flag is refused naming it, and so is the
  # MALFORMED flag and value (replacing that flag's value in ARGS). One call per tool; %TMP% is a
  # fresh temporary folder.
  function(dh_vlm_cli_test tool)
    add_test(NAME cli_${tool} COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/test/tools/cli_test.sh $<TARGET_FILE:${tool}>
                                      ${ARGN})
  endfunction()
  # The nodelet parameter files against the code: every key read, "optional" ones not required.
  add_test(NAME config_keys COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/test/tools/config_keys_test.py
                                    ${CMAKE_CURRENT_SOURCE_DIR})
  set(DH_VLM_TEST_TOKENIZER_DIR ${DH_VLM_TEST_DATA_DIR}/tokenizer)
  dh_vlm_cli_test(train_dhvlm FLAGS --stage --config --data --val-data --qa --val-qa --out --model-config --init --llm
                  --tokenizer --infra --ego --seed --steps --threads --resume --stop-after --write-corpus
                  MALFORMED --stage 7 ARGS --data %TMP% --stage 2 --config %TMP%/c.yaml --out %TMP%/o)
  dh_vlm_cli_test(synthesize_spd FLAGS --out --sequences --frames --seed --scenario --lanes --images --min-points
                  --single-thread --clutter-config --no-clutter MALFORMED --frames abc ARGS --out %TMP%/spd --sequences 1 --frames 1)
  dh_vlm_cli_test(bench_synthesize FLAGS --sequences --frames --scenario --out --no-clutter MALFORMED --sequences x1
                  ARGS --sequences 1 --frames 1 --out %TMP%/bench)
  dh_vlm_cli_test(build_background FLAGS --bag --root --format --out --intersection --lidar-id --topic --world-frame
                  --sensor-frame --learning-rate --fraction --min-sweeps --max-sweeps MALFORMED --fraction x0.6
                  ARGS --root %TMP% --format dair-v2x-c --out %TMP%/x.bg)
  dh_vlm_cli_test(cloud_stats FLAGS --root --format --frames --json --cluster-range --cluster-tolerance MALFORMED --frames x2
                  ARGS --root %TMP% --format spd --frames 1)
  dh_vlm_cli_test(dairv2x_to_bag FLAGS --root --format --sequence --all --out --images --skip-missing
                  MALFORMED --format bogus ARGS --root %TMP% --format spd --all --out %TMP%/x.bag)
  dh_vlm_cli_test(tokenize FLAGS --tokenizer --text --file --lines --decode --no-special --pieces
                  MALFORMED --decode abc ARGS --tokenizer ${DH_VLM_TEST_TOKENIZER_DIR}/tokenizer.json --decode 1)
  dh_vlm_cli_test(train_bpe FLAGS --corpus --vocab-size --out --special --no-default-specials --min-frequency
                  --no-nfc MALFORMED --min-frequency 2x
                  ARGS --corpus ${DH_VLM_TEST_TOKENIZER_DIR}/corpus.txt --vocab-size 300 --out %TMP%/tok.json)
  set(DH_VLM_TINY_MODEL ${DH_VLM_TEST_DATA_DIR}/golden/qwen2-tiny)
  dh_vlm_cli_test(llm_forward FLAGS --model --tokens --prompt --tokenizer --chat --layers --dump --dtype --storage
                  --threads --tune MALFORMED --threads two ARGS --model ${DH_VLM_TINY_MODEL} --tokens 5,17)
  dh_vlm_cli_test(bench_llm FLAGS --arch --model --random-weights --dtype --storage --prompt-tokens --gen-tokens
                  --threads --seed --repeat --tune --no-packed --team --no-team --json --kernels MALFORMED
                  --gen-tokens 1.5 ARGS --model ${DH_VLM_TINY_MODEL} --prompt-tokens 4 --gen-tokens 1 --repeat 1)
  dh_vlm_cli_test(build_dataset FLAGS --root --format --spd-root --out --split --queries --grid-size --grid-resolution --max-samples
                  --no-point-stats MALFORMED --queries bogus ARGS --root %TMP%/none --out %TMP%/ds)
  dh_vlm_cli_test(make_qa FLAGS --dataset --out --stride --max-candidates --stats-json MALFORMED --stride x
                  ARGS --dataset %TMP%/none --out %TMP%/qa.jsonl)
  dh_vlm_cli_test(evaluate_perception FLAGS --root --format --split --json --quiet --dump --dair-part --classifier
                  --classifier-file --min-detection-score --confirm-score --instant-confirm-score --score-region
                  --view-margin --duplicate-margin --background --online-background --no-background --stage-times
                  MALFORMED --split bogus
                  ARGS --root %TMP% --format spd)
  dh_vlm_cli_test(train_cluster_classifier FLAGS --out --spd --dair --dair-part --spd-stride --real-weight
                  --balance-power --max-class-weight --margin --min-fraction --rounds --depth --learning-rate --l2
                  --bins --subsample --seed MALFORMED --rounds x2 ARGS --out %TMP%/m.json --spd %TMP%/none)
  dh_vlm_cli_test(evaluate_planning FLAGS --root --dataset --split --queries --mode --ratio --encoding
                  --max-guidance-age --infra-model --ego-model --infra-storage --ego-storage --max-samples
                  --advice-tokens --threads --json
                  --activation-png MALFORMED --ratio x5 ARGS --dataset %TMP%/none --mode constant-velocity)
  dh_vlm_cli_test(bench_perception FLAGS --root --sweeps --repeats --fusion-agents --fusion-repeats --seed --json
                  MALFORMED --sweeps x3 ARGS --root %TMP% --sweeps 1 --repeats 1)
  dh_vlm_cli_test(bench_dhvlm FLAGS --infra-arch --ego-arch --infra-model --ego-model --random-weights --agents --lanes
                  --gen-tokens --dtype --infra-storage --ego-storage --threads --repeat --seed --json MALFORMED --agents x3
                  ARGS --infra-arch tiny --ego-arch tiny --random-weights --agents 4 --lanes 2 --gen-tokens 2 --repeat 1
                  --json)
  dh_vlm_cli_test(dhvlm_new_model FLAGS --config --llm --guidance-dim --seed --out MALFORMED --seed x4 ARGS --config
                  ${CMAKE_CURRENT_SOURCE_DIR}/config/models/dhvlm-ego-tiny.yaml --llm ${DH_VLM_TEST_DATA_DIR}/golden/qwen2-tiny
                  --out %TMP%/ego)
  dh_vlm_cli_test(bench_ops FLAGS --rows --keys --threads MALFORMED --rows 1,x ARGS --rows 1 --keys 4)


  # Plain gtests of the ROS glue that need no ROS master (conversions, bag writing read back
  # through the rosbag API): test/ros/NAME_test.cpp -> NAME_test, linked to dh_vlm_ros and
  # dh_vlm_sim (the synthetic generator makes their data sets).
  file(GLOB DH_VLM_ROS_GTESTS CONFIGURE_DEPENDS test/ros/*_test.cpp)
  foreach(src ${DH_VLM_ROS_GTESTS})
    get_filename_component(name ${src} NAME_WE)
    catkin_add_gtest(${name} ${src} WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
    target_compile_options(${name} PRIVATE ${DH_VLM_WARNINGS})
    target_compile_definitions(${name} PRIVATE DH_VLM_TEST_DATA_DIR="${DH_VLM_TEST_DATA_DIR}")
    target_link_libraries(${name} dh_vlm_ros dh_vlm_sim gtest_main)
  endforeach()
  # The guidance conversions are checked against the codec that signs and verifies.
  target_link_libraries(guidance_conversions_test dh_vlm_model)

  # ROS-level tests that need a master (playback, latching, subscriptions): test/ros/NAME.test
  # (+ optional NAME_node.cpp gtest executable it starts, linked like the plain ones above).
  find_package(rostest REQUIRED)
  file(GLOB DH_VLM_ROS_TEST_NODES CONFIGURE_DEPENDS test/ros/*_node.cpp)
  foreach(src ${DH_VLM_ROS_TEST_NODES})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} EXCLUDE_FROM_ALL ${src})
    target_compile_options(${name} PRIVATE ${DH_VLM_WARNINGS})
    target_compile_definitions(${name} PRIVATE DH_VLM_TEST_DATA_DIR="${DH_VLM_TEST_DATA_DIR}")
    target_link_libraries(${name} dh_vlm_ros dh_vlm_sim ${GTEST_LIBRARIES} gtest)
    add_dependencies(tests ${name})
  endforeach()
  # The channel's test node also checks ros/guidance_params.h, which uses the model library.
  target_link_libraries(v2x_channel_node dh_vlm_model)
  # The cooperative rostest writes models and loads the model nodelets in-process.
  target_link_libraries(cooperative_pipeline_node dh_vlm_ros_cooperative)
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
