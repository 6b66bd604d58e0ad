// Calibration, label and HD-map files: handcrafted files in the real data sets' quirks
// (string-typed numbers, class casing, "" relative errors, "(x, y)" points), round trips
// through the writers, and every error path naming file and field.
#include <gtest/gtest.h>

#include "data_test_util.h"
#include "dh_vlm/data/calib.h"
#include "dh_vlm/data/hd_map.h"
#include "dh_vlm/data/labels.h"

#include <cmath>

using namespace dh_vlm::data;
using dh_vlm_test::expectError;
using dh_vlm_test::ScratchDir;
using dh_vlm_test::writeText;

TEST(DataCalib, ReadsNestedLidarToNovatelWithStringNumbers)
{
  ScratchDir dir;
  const std::string path = dir.file("lidar_to_novatel.json");
  writeText(path, R"({"transform": {"rotation": [[0, -1, 0], ["1", 0, 0], [0, 0, 1]],
                      "translation": [[0.5], ["-1.25"], [2]]}})");
  const Eigen::Isometry3d t = readLidarToNovatel(path);
  // R rotates +x to +y: (1, 0, 0) -> (0, 1, 0) + t.
  EXPECT_TRUE(t.linear().isApprox((Eigen::Matrix3d() << 0, -1, 0, 1, 0, 0, 0, 0, 1).finished()));
  EXPECT_TRUE((t * Eigen::Vector3d(1, 0, 0)).isApprox(Eigen::Vector3d(0.5, -0.25, 2.0)));
}

TEST(DataCalib, FlatTranslationAndRelativeErrorVariants)
{
  ScratchDir dir;
  writeText(dir.file("a.json"), R"({"rotation": [1,0,0, 0,1,0, 0,0,1], "translation": [1, 2, 3],
                                    "relative_error": {"delta_x": "0.5", "delta_y": -0.25}})");
  const TransformCalib a = readTransformCalib(dir.file("a.json"));
  EXPECT_TRUE(a.transform.translation().isApprox(Eigen::Vector3d(1, 2, 3)));
  ASSERT_TRUE(a.relative_error.has_value());
  EXPECT_DOUBLE_EQ(a.relative_error->delta_x, 0.5);
  EXPECT_DOUBLE_EQ(a.relative_error->delta_y, -0.25);
  writeText(dir.file("b.json"), R"({"rotation": [[1,0,0],[0,1,0],[0,0,1]], "translation": [[1],[2],[3]],
                                    "relative_error": ""})");
  EXPECT_FALSE(readTransformCalib(dir.file("b.json")).relative_error.has_value());
  writeText(dir.file("c.json"), R"({"rotation": [[1,0,0],[0,1,0],[0,0,1]], "translation": [[1],[2],[3]],
                                    "relative_error": {"delta_x": "", "delta_y": ""}})");
  EXPECT_FALSE(readTransformCalib(dir.file("c.json")).relative_error.has_value());
}

TEST(DataCalib, TransformRoundTrip)
{
  ScratchDir dir;
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  t.linear() = (Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(-0.1, Eigen::Vector3d::UnitX()))
                   .toRotationMatrix();
  t.translation() = Eigen::Vector3d(123456.789, -98765.4321, 12.5);
  for (bool nested : {false, true})
  {
    const std::string path = dir.file(nested ? "n.json" : "f.json");
    writeTransform(path, t, nested);
    EXPECT_TRUE(readTransform(path, nested).isApprox(t, 1e-15));
    // The translation is written as a 3x1 column, as in the data sets.
    EXPECT_NE(dh_vlm_test::readText(path).find("\"translation\":[[123456.789],"), std::string::npos);
  }
}

TEST(DataCalib, WrongShapesAndMissingFieldsNameFileAndField)
{
  ScratchDir dir;
  const std::string path = dir.file("bad.json");
  writeText(path, R"({"transform": {"rotation": [[1,0,0],[0,1,0]], "translation": [[0],[0],[0]]}})");
  expectError([&] { readLidarToNovatel(path); }, {path, "transform.rotation", "expected 3x3", "2 rows"});
  writeText(path, R"({"rotation": [[1,0,0],[0,1],[0,0,1]], "translation": [[0],[0],[0]]})");
  expectError([&] { readTransform(path); }, {path, "rotation[1]", "expected 3x3"});
  writeText(path, R"({"rotation": [[1,0,0],[0,1,0],[0,0,1]], "translation": [[0],[0]]})");
  expectError([&] { readTransform(path); }, {path, "translation", "expected 3x1"});
  writeText(path, R"({"rotation": [[1,0,0],[0,1,0],[0,0,1]], "translation": [[0],["abc"],[0]]})");
  expectError([&] { readTransform(path); }, {path, "translation[1][0]", "expected a number"});
  writeText(path, R"({"rotation": [[1,0,0],[0,1,0],[0,0,1]]})");
  expectError([&] { readTransform(path); }, {path, "translation", "missing"});
  // lidar_to_novatel without the "transform" level.
  writeText(path, R"({"rotation": [[1,0,0],[0,1,0],[0,0,1]], "translation": [[0],[0],[0]]})");
  expectError([&] { readLidarToNovatel(path); }, {path, "transform", "missing"});
}

TEST(DataCalib, OrthonormalizedGivesTheNearestRotation)
{
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  const Eigen::Matrix3d r = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  // A rotation scaled by 1.001 along its first column and slightly skewed, as real files are.
  Eigen::Matrix3d skew = r;
  skew.col(0) *= 1.001;
  skew(0, 1) += 1e-4;
  t.linear() = skew;
  t.translation() = Eigen::Vector3d(4, 5, 6);
  const Eigen::Isometry3d o = orthonormalized(t);
  EXPECT_TRUE((o.linear() * o.linear().transpose()).isApprox(Eigen::Matrix3d::Identity(), 1e-12));
  EXPECT_NEAR(o.linear().determinant(), 1.0, 1e-12);
  EXPECT_LT((o.linear() - r).norm(), 2e-3);
  EXPECT_EQ(o.translation(), t.translation());
  // An exact rotation is unchanged.
  t.linear() = r;
  EXPECT_TRUE(orthonormalized(t).linear().isApprox(r, 1e-12));
}

TEST(DataCalib, MissingFileAndMalformedJson)
{
  ScratchDir dir;
  expectError([&] { readTransform(dir.file("nope.json")); }, {dir.file("nope.json"), "file not found"});
  writeText(dir.file("m.json"), R"({"rotation": [[1,0,0],)");
  expectError([&] { readTransform(dir.file("m.json")); }, {dir.file("m.json"), "malformed JSON"});
}

TEST(DataCalib, CameraIntrinsicFromCamKOrP)
{
  ScratchDir dir;
  writeText(dir.file("k.json"), R"({"cam_K": [1000, 0, 960, 0, "1001", 540, 0, 0, 1], "cam_D": [-0.1, "0.01", 0, 0, 0],
                                    "width": 1920, "height": "1080"})");
  const CameraIntrinsic k = readCameraIntrinsic(dir.file("k.json"));
  EXPECT_DOUBLE_EQ(k.K(1, 1), 1001.0);
  EXPECT_DOUBLE_EQ(k.K(0, 2), 960.0);
  EXPECT_EQ(k.D, (std::vector<double>{-0.1, 0.01, 0, 0, 0}));
  EXPECT_EQ(k.width, 1920);
  EXPECT_EQ(k.height, 1080);
  writeText(dir.file("p.json"), R"({"P": [[800, 0, 320, 5], [0, 810, 240, 6], [0, 0, 1, 0]]})");
  const CameraIntrinsic p = readCameraIntrinsic(dir.file("p.json"));
  EXPECT_TRUE(p.K.isApprox((Eigen::Matrix3d() << 800, 0, 320, 0, 810, 240, 0, 0, 1).finished()));
  writeText(dir.file("x.json"), R"({"cam_K": [1, 0, 0, 0, 1, 0, 0, 0]})");
  expectError([&] { readCameraIntrinsic(dir.file("x.json")); }, {dir.file("x.json"), "cam_K", "8 values"});
  writeCameraIntrinsic(dir.file("w.json"), k);
  const CameraIntrinsic back = readCameraIntrinsic(dir.file("w.json"));
  EXPECT_TRUE(back.K.isApprox(k.K));
  EXPECT_EQ(back.D, k.D);
  EXPECT_EQ(back.width, 1920);
}

TEST(DataLabels, HandcraftedFileWithStringNumbersAndOddCasing)
{
  ScratchDir dir;
  const std::string path = dir.file("label.json");
  writeText(path, R"([
    {"token": "t0", "type": "car", "track_id": "12", "truncated_state": "1", "occluded_state": 2, "alpha": "-1.5",
     "2d_box": {"xmin": "10.5", "ymin": 20, "xmax": 30, "ymax": "40"},
     "3d_dimensions": {"h": "1.5", "w": 1.8, "l": "4.2"}, "3d_location": {"x": "10", "y": -2.5, "z": "-0.8"},
     "rotation": "0.25"},
    {"token": "t1", "type": "Trafficcone", "track_id": 3, "truncated_state": 0, "occluded_state": "0", "alpha": 0,
     "2d_box": {"xmin": 0, "ymin": 0, "xmax": 0, "ymax": 0},
     "3d_dimensions": {"h": 0.7, "w": 0.4, "l": 0.4}, "3d_location": {"x": 1, "y": 2, "z": 3}, "rotation": 0},
    {"type": "PEDESTRIAN", "3d_dimensions": {"h": 1.7, "w": 0.6, "l": 0.6}, "3d_location": {"x": 0, "y": 0, "z": 0},
     "rotation": 3.0, "from_side": "inf", "veh_pointcloud_timestamp": "-1", "inf_pointcloud_timestamp": "1626155123830000",
     "veh_frame_id": "-1", "inf_frame_id": "000007", "veh_track_id": "-1", "inf_track_id": "44", "veh_token": "-1",
     "inf_token": "abc"},
    {"type": "Barrow_list", "3d_dimensions": {"h": 1, "w": 1, "l": 1}, "3d_location": {"x": 0, "y": 0, "z": 0},
     "rotation": 0}
  ])");
  const std::vector<Label> l = readLabels(path);
  ASSERT_EQ(l.size(), 4u);
  EXPECT_EQ(l[0].type, ObjectClass::kCar);
  EXPECT_EQ(l[0].type_name, "car");
  EXPECT_EQ(l[0].track_id, "12");
  EXPECT_EQ(l[0].truncated_state, 1);
  EXPECT_EQ(l[0].occluded_state, 2);
  EXPECT_DOUBLE_EQ(l[0].alpha, -1.5);
  EXPECT_DOUBLE_EQ(l[0].box_2d.xmin, 10.5);
  EXPECT_DOUBLE_EQ(l[0].box_2d.ymax, 40.0);
  EXPECT_DOUBLE_EQ(l[0].box.h, 1.5);
  EXPECT_DOUBLE_EQ(l[0].box.l, 4.2);
  EXPECT_EQ(l[0].box.center, Eigen::Vector3d(10.0, -2.5, -0.8));
  EXPECT_DOUBLE_EQ(l[0].box.yaw, 0.25);
  EXPECT_FALSE(l[0].has_cooperative);
  EXPECT_EQ(l[1].type, ObjectClass::kTrafficCone);
  EXPECT_EQ(l[1].track_id, "3");
  EXPECT_EQ(l[2].type, ObjectClass::kPedestrian);
  ASSERT_TRUE(l[2].has_cooperative);
  EXPECT_EQ(l[2].cooperative.from_side, "inf");
  EXPECT_EQ(l[2].cooperative.veh_pointcloud_timestamp_us, -1);
  EXPECT_EQ(l[2].cooperative.inf_pointcloud_timestamp_us, 1626155123830000);
  EXPECT_EQ(l[2].cooperative.veh_frame_id, "");
  EXPECT_EQ(l[2].cooperative.inf_frame_id, "000007");
  EXPECT_EQ(l[2].cooperative.inf_track_id, "44");
  EXPECT_EQ(l[2].cooperative.inf_token, "abc");
  EXPECT_EQ(l[3].type, ObjectClass::kBarrowlist);
}

TEST(DataLabels, ObjectClassParsingIgnoresCase)
{
  EXPECT_EQ(parseObjectClass("TRUCK"), ObjectClass::kTruck);
  EXPECT_EQ(parseObjectClass("motorCyclist"), ObjectClass::kMotorcyclist);
  EXPECT_EQ(parseObjectClass("Traffic Cone"), ObjectClass::kTrafficCone);
  EXPECT_EQ(parseObjectClass("tricyclist"), ObjectClass::kTricyclist);
  EXPECT_EQ(parseObjectClass("Van"), ObjectClass::kVan);
  EXPECT_EQ(parseObjectClass("bus"), ObjectClass::kBus);
  EXPECT_EQ(parseObjectClass("cyclist"), ObjectClass::kCyclist);
  EXPECT_EQ(parseObjectClass("Zeppelin"), ObjectClass::kUnknown);
  EXPECT_EQ(objectClassName(ObjectClass::kTrafficCone), "TrafficCone");
}

TEST(DataLabels, RoundTripKeepsEveryField)
{
  ScratchDir dir;
  Label a;
  a.token = "tok";
  a.type = ObjectClass::kBus;
  a.track_id = "9";
  a.truncated_state = 2;
  a.occluded_state = 1;
  a.alpha = 0.75;
  a.box_2d = {1, 2, 3, 4};
  a.box.center = Eigen::Vector3d(1.25, -3.5, 0.5);
  a.box.l = 11.0;
  a.box.w = 2.5;
  a.box.h = 3.2;
  a.box.yaw = -2.0;
  Label b = a;
  b.type = ObjectClass::kCyclist;
  b.type_name = "cyclist";
  b.has_cooperative = true;
  b.cooperative = {"coop", 1626155123800000, 1626155123830000, "000001", "000002", "5", "6", "vt", "it"};
  b.world_8_points = {{1, 2, 3}, {4, 5, 6}, {7, 8, 9}, {1, 1, 1}, {2, 2, 2}, {3, 3, 3}, {4, 4, 4}, {5, 5, 5}};
  writeLabels(dir.file("l.json"), {a, b});
  const auto back = readLabels(dir.file("l.json"));
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back[0].type_name, "Bus");
  EXPECT_EQ(back[1].type_name, "cyclist");
  for (int i = 0; i < 2; ++i)
  {
    const Label& in = i == 0 ? a : b;
    const Label& out = back[i];
    EXPECT_EQ(out.token, in.token);
    EXPECT_EQ(out.type, in.type);
    EXPECT_EQ(out.track_id, in.track_id);
    EXPECT_EQ(out.truncated_state, in.truncated_state);
    EXPECT_EQ(out.occluded_state, in.occluded_state);
    EXPECT_EQ(out.alpha, in.alpha);
    EXPECT_EQ(out.box_2d.xmin, in.box_2d.xmin);
    EXPECT_EQ(out.box_2d.ymax, in.box_2d.ymax);
    EXPECT_EQ(out.box.center, in.box.center);
    EXPECT_EQ(out.box.l, in.box.l);
    EXPECT_EQ(out.box.w, in.box.w);
    EXPECT_EQ(out.box.h, in.box.h);
    EXPECT_EQ(out.box.yaw, in.box.yaw);
    EXPECT_EQ(out.has_cooperative, in.has_cooperative);
    EXPECT_EQ(out.world_8_points, in.world_8_points);
  }
  const CooperativeLabelInfo& c = back[1].cooperative;
  EXPECT_EQ(c.from_side, "coop");
  EXPECT_EQ(c.veh_pointcloud_timestamp_us, 1626155123800000);
  EXPECT_EQ(c.inf_pointcloud_timestamp_us, 1626155123830000);
  EXPECT_EQ(c.veh_frame_id, "000001");
  EXPECT_EQ(c.inf_frame_id, "000002");
  EXPECT_EQ(c.veh_track_id, "5");
  EXPECT_EQ(c.inf_track_id, "6");
  EXPECT_EQ(c.veh_token, "vt");
  EXPECT_EQ(c.inf_token, "it");
}

TEST(DataLabels, ErrorsNameFileAndField)
{
  ScratchDir dir;
  const std::string path = dir.file("l.json");
  writeText(path, R"([{"type": "Car", "3d_dimensions": {"h": 1, "w": 1}, "3d_location": {"x": 0, "y": 0, "z": 0},
                       "rotation": 0}])");
  expectError([&] { readLabels(path); }, {path, "[0].3d_dimensions.l", "missing"});
  writeText(path,
            R"([{"type": "Car", "3d_dimensions": {"h": 1, "w": 1, "l": 1}, "3d_location": {"x": 0, "y": 0, "z": 0},
                       "rotation": 0},
                      {"type": "Car", "3d_dimensions": {"h": 1, "w": 1, "l": 1}, "3d_location": {"x": "1,5", "y": 0, "z": 0},
                       "rotation": 0}])");
  expectError([&] { readLabels(path); }, {path, "[1].3d_location.x", "expected a number"});
  writeText(path, R"({"type": "Car"})");
  expectError([&] { readLabels(path); }, {path, "expected a JSON list"});
  writeText(path, R"([{"type": "Car", )");
  expectError([&] { readLabels(path); }, {path, "malformed JSON"});
  expectError([&] { readLabels(dir.file("none.json")); }, {dir.file("none.json"), "file not found"});
  writeText(path,
            R"([{"type": "Car", "3d_dimensions": {"h": 1, "w": 1, "l": 1}, "3d_location": {"x": 0, "y": 0, "z": 0},
                       "rotation": 0, "world_8_points": [[0, 0, 0], [1, 1, 1]]}])");
  expectError([&] { readLabels(path); }, {path, "[0].world_8_points", "expected 8x3"});
}

TEST(DataHdMap, HandcraftedMapWithStringPoints)
{
  ScratchDir dir;
  const std::string path = dir.file("maps/yizhuang06.json");
  writeText(path, R"J({
    "LANE": {"lane_2": {"lane_type": "BIKING", "is_intersection": "False", "has_traffic_control": true,
                        "turn_direction": "NO_TURN",
                        "centerline": ["(10.5, 20.25)", "(11, 21)"], "left_boundary": ["(10, 20)", [11.0, 21.0]],
                        "right_boundary": ["( 12.0 , -3e1 )"], "predecessors": ["lane_1"], "successors": [],
                        "l_neighbor_id": "None", "r_neighbor_id": "lane_3"},
             "lane_1": {"lane_type": "CITY_DRIVING", "is_intersection": 1, "centerline": ["(0, 0)", "(1, 1)"]}},
    "JUNCTION": {"j1": {"polygon": ["(0, 0)", "(10, 0)", "(10, 10)"]}},
    "CROSSWALK": {"c1": {"polygon": ["(1, 1)", "(2, 1)", "(2, 2)", "(1, 2)"]}},
    "STOPLINE": {"s1": {"centerline": ["(5, 5)", "(6, 5)"]}},
    "SIGNAL": {}
  })J");
  const HdMap map = readHdMap(path);
  EXPECT_EQ(map.location, "yizhuang06");
  ASSERT_EQ(map.lanes.size(), 2u);
  EXPECT_EQ(map.lanes[0].id, "lane_1");  // sorted by id
  EXPECT_TRUE(map.lanes[0].is_intersection);
  const MapLane* lane = map.findLane("lane_2");
  ASSERT_NE(lane, nullptr);
  EXPECT_EQ(lane->lane_type, "BIKING");
  EXPECT_FALSE(lane->is_intersection);
  EXPECT_TRUE(lane->has_traffic_control);
  EXPECT_EQ(lane->centerline[0], Eigen::Vector2d(10.5, 20.25));
  EXPECT_EQ(lane->left_boundary[1], Eigen::Vector2d(11.0, 21.0));
  EXPECT_EQ(lane->right_boundary[0], Eigen::Vector2d(12.0, -30.0));
  EXPECT_EQ(lane->predecessors, std::vector<std::string>{"lane_1"});
  EXPECT_EQ(lane->l_neighbor_id, "");
  EXPECT_EQ(lane->r_neighbor_id, "lane_3");
  ASSERT_EQ(map.junctions.size(), 1u);
  EXPECT_EQ(map.junctions[0].points.size(), 3u);
  ASSERT_EQ(map.crosswalks.size(), 1u);
  ASSERT_EQ(map.stop_lines.size(), 1u);
  EXPECT_EQ(map.stop_lines[0].points[1], Eigen::Vector2d(6.0, 5.0));
  EXPECT_EQ(map.findLane("nope"), nullptr);
}

TEST(DataHdMap, RoundTripAndErrors)
{
  ScratchDir dir;
  HdMap map;
  map.location = "loc";
  MapLane lane;
  lane.id = "L1";
  lane.lane_type = "LEFT_TURN_WAITING_ZONE";
  lane.turn_direction = "LEFT";
  lane.is_intersection = true;
  lane.centerline = {{1.0 / 3.0, 123456.789}, {-0.1, 2.0}};
  lane.left_boundary = {{0.0, 0.0}};
  lane.right_boundary = {{1.0, 1.0}};
  lane.successors = {"L2"};
  lane.l_neighbor_id = "L0";
  map.lanes.push_back(lane);
  map.junctions.push_back({"J", {{0, 0}, {1, 0}, {1, 1}}});
  map.stop_lines.push_back({"S", {{0, 0}, {1, 0}}});
  const std::string path = dir.file("loc.json");
  writeHdMap(path, map);
  EXPECT_NE(dh_vlm_test::readText(path).find("\"(0, 0)\""), std::string::npos);
  const HdMap back = readHdMap(path);
  ASSERT_EQ(back.lanes.size(), 1u);
  EXPECT_EQ(back.lanes[0].centerline, lane.centerline);  // %.17g keeps doubles exact
  EXPECT_EQ(back.lanes[0].lane_type, lane.lane_type);
  EXPECT_EQ(back.lanes[0].turn_direction, "LEFT");
  EXPECT_TRUE(back.lanes[0].is_intersection);
  EXPECT_EQ(back.lanes[0].successors, lane.successors);
  EXPECT_EQ(back.lanes[0].l_neighbor_id, "L0");
  EXPECT_EQ(back.lanes[0].r_neighbor_id, "");
  EXPECT_EQ(back.junctions[0].points, map.junctions[0].points);
  EXPECT_EQ(back.stop_lines[0].points, map.stop_lines[0].points);

  writeText(path, R"J({"LANE": {"a": {"centerline": ["(1, 2)", "(3; 4)"]}}})J");
  expectError([&] { readHdMap(path); }, {path, "LANE.a.centerline[1]", "(3; 4)"});
  writeText(path, R"J({"JUNCTION": {"j": {"points": []}}})J");
  expectError([&] { readHdMap(path); }, {path, "JUNCTION.j.polygon", "missing"});
  writeText(path, R"J({"LANE": [1, 2]})J");
  expectError([&] { readHdMap(path); }, {path, "LANE"});
  EXPECT_EQ(parseMapPoint("(1.5, -2)", "f", "p"), Eigen::Vector2d(1.5, -2.0));
  EXPECT_EQ(parseMapPoint("(1.5, -2, 7)", "f", "p"), Eigen::Vector2d(1.5, -2.0));
  expectError([] { parseMapPoint("(1.5)", "f.json", "LANE.x"); }, {"f.json", "LANE.x"});
  expectError([] { parseMapPoint("(1, 2, 3, 4)", "f.json", "LANE.x"); }, {"f.json", "LANE.x"});
}
