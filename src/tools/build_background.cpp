// build_background: learns the static background of a roadside LiDAR (background_model.h) from
// a rosbag (the sweeps on /infrastructure/lidar/points, the pose world -> infrastructure_lidar
// from /tf_static or /tf) or directly from a DAIR-V2X-C / V2X-Seq-SPD root (every roadside
// sweep of one intersection, in time order), and writes the per-intersection background file
// that the Perception nodelet (background_file) and evaluate_perception (--background) load.
#include "cli.h"
#include "dh_vlm/common/error.h"
#include "dh_vlm/perception/background_model.h"
#include "dh_vlm/perception/roadside_sweeps.h"
#include "dh_vlm/ros/conversions.h"
#include "dh_vlm/ros/names.h"

#include <rosbag/bag.h>
#include <rosbag/view.h>
#include <sensor_msgs/PointCloud2.h>
#include <tf2_msgs/TFMessage.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <optional>
#include <set>
#include <string>
#include <vector>

namespace
{
using dh_vlm::Error;
using dh_vlm::perception::BackgroundIdentity;
using dh_vlm::perception::BackgroundModel;
using dh_vlm::perception::BackgroundModelConfig;

struct Arguments
{
  std::string bag;
  std::string root;
  std::string format = "dair-v2x-c";
  std::string out;
  std::string intersection;
  std::string lidar_id;
  std::string topic = dh_vlm::rosglue::kInfrastructurePointsTopic;
  std::string world_frame = dh_vlm::rosglue::kWorldFrame;
  std::string sensor_frame = dh_vlm::rosglue::kInfrastructureLidarFrame;
  double learning_rate = BackgroundModelConfig().learning_rate;
  double fraction = BackgroundModelConfig().background_fraction;
  int min_sweeps = BackgroundModelConfig().min_sweeps;
  long max_sweeps = 0;
};

struct Learned
{
  long sweeps = 0;
  long points = 0;
  // The pose of every sweep's time, for the spread printed at the end.
  std::vector<Eigen::Isometry3d> poses;
};

void printPoseSpread(const Eigen::Isometry3d& reference, const std::vector<Eigen::Isometry3d>& poses)
{
  double t = 0.0, r = 0.0;
  for (const Eigen::Isometry3d& p : poses)
  {
    const dh_vlm::perception::PoseDifference d = dh_vlm::perception::poseDifference(reference, p);
    t = std::max(t, d.translation);
    r = std::max(r, d.rotation_deg);
  }
  std::printf("sensor pose: %zu values, largest difference from the one saved %.3f m, %.3f deg\n", poses.size(), t, r);
}

// The sweeps of the bag: the pose is the first world -> sensor edge on /tf_static or /tf.
Learned learnBag(const Arguments& a, BackgroundModel& model, BackgroundIdentity& identity)
{
  rosbag::Bag bag;
  try
  {
    bag.open(a.bag, rosbag::bagmode::Read);
  }
  catch (const rosbag::BagException& e)
  {
    throw Error(a.bag, "", std::string("cannot open the bag: ") + e.what());
  }
  Learned l;
  std::optional<Eigen::Isometry3d> pose;
  rosbag::View view(bag, rosbag::TopicQuery(std::vector<std::string>{a.topic, "/tf", "/tf_static"}));
  for (const rosbag::MessageInstance& m : view)
  {
    if (const auto tf = m.instantiate<tf2_msgs::TFMessage>())
    {
      for (const geometry_msgs::TransformStamped& t : tf->transforms)
      {
        if (t.header.frame_id == a.world_frame && t.child_frame_id == a.sensor_frame)
        {
          const Eigen::Isometry3d p = dh_vlm::rosglue::fromTransformMsg(t.transform);
          if (!pose)
          {
            pose = p;
          }
          l.poses.push_back(p);
        }
      }
      continue;
    }
    const auto msg = m.instantiate<sensor_msgs::PointCloud2>();
    if (!msg || m.getTopic() != a.topic)
    {
      continue;
    }
    if (msg->header.frame_id != a.sensor_frame)
    {
      throw Error(a.bag, a.topic, "cloud in frame '" + msg->header.frame_id + "', expected '" + a.sensor_frame + "'");
    }
    dh_vlm::data::PointCloud cloud;
    try
    {
      cloud = dh_vlm::rosglue::fromPointCloud2(*msg);
    }
    catch (const Error& e)
    {
      throw Error(a.bag, a.topic,
                  std::string("sweep at ") + std::to_string(msg->header.stamp.toSec()) + ": " + e.what());
    }
    model.update(cloud);
    ++l.sweeps;
    l.points += static_cast<long>(cloud.size());
    if (a.max_sweeps > 0 && l.sweeps >= a.max_sweeps)
    {
      break;
    }
  }
  if (l.sweeps == 0)
  {
    throw Error(a.bag, a.topic, "no sensor_msgs/PointCloud2 message on this topic");
  }
  if (!pose)
  {
    throw Error(a.bag, "/tf_static, /tf",
                "no transform " + a.world_frame + " -> " + a.sensor_frame + ": the sensor pose is unknown");
  }
  identity.sensor_to_world = *pose;
  return l;
}

// Every roadside sweep of one intersection of a data set root, in time order.
Learned learnRoot(const Arguments& a, BackgroundModel& model, BackgroundIdentity& identity)
{
  const std::vector<dh_vlm::perception::RoadsideSweep> all = dh_vlm::perception::readRoadsideSweeps(a.root, a.format);
  std::set<std::string> intersections;
  for (const auto& s : all)
  {
    intersections.insert(s.intersection);
  }
  if (identity.intersection.empty())
  {
    if (intersections.size() != 1)
    {
      std::string list;
      for (const std::string& i : intersections)
      {
        list += " " + i;
      }
      throw Error(a.root, "intersection_loc",
                  "the root holds several intersections (" + list.substr(1) + "): name one with --intersection");
    }
    identity.intersection = *intersections.begin();
  }
  Learned l;
  std::set<std::string> lidar_ids;
  for (const auto& s : all)
  {
    if (s.intersection != identity.intersection)
    {
      continue;
    }
    const dh_vlm::data::PointCloud cloud = dh_vlm::perception::loadRoadsideCloud(s);
    const Eigen::Isometry3d pose = dh_vlm::perception::loadRoadsidePose(s);
    if (l.sweeps == 0)
    {
      identity.sensor_to_world = pose;
    }
    l.poses.push_back(pose);
    if (!s.lidar_id.empty())
    {
      lidar_ids.insert(s.lidar_id);
    }
    model.update(cloud);
    ++l.sweeps;
    l.points += static_cast<long>(cloud.size());
    if (a.max_sweeps > 0 && l.sweeps >= a.max_sweeps)
    {
      break;
    }
  }
  if (l.sweeps == 0)
  {
    throw Error(a.root, "intersection_loc", "no roadside sweep of intersection " + identity.intersection);
  }
  if (identity.lidar_id.empty() && lidar_ids.size() == 1)
  {
    identity.lidar_id = *lidar_ids.begin();
  }
  else if (identity.lidar_id.empty() && lidar_ids.size() > 1)
  {
    std::fprintf(stderr, "build_background: warning: several lidar_id values at %s; none saved\n",
                 identity.intersection.c_str());
  }
  return l;
}

}  // namespace

int main(int argc, char** argv)
{
  Arguments a;
  CLI::App app{
      "Learns the static background of a roadside LiDAR from a bag (or a DAIR-V2X-C / V2X-Seq-SPD root) into one "
      "background file per intersection.",
      "build_background"};
  dh_vlm::tools::configureApp(app);
  CLI::Option* bag = app.add_option("--bag", a.bag, "rosbag with the roadside sweeps and tf")->check(CLI::ExistingFile);
  CLI::Option* root =
      app.add_option("--root", a.root, "data set root instead of a bag")->check(CLI::ExistingDirectory)->excludes(bag);
  app.add_option("--format", a.format, "layout of --root")
      ->check(CLI::IsMember({"dair-v2x-c", "spd"}))
      ->capture_default_str();
  app.add_option("--out", a.out, "background file to write")->required();
  app.add_option("--intersection", a.intersection,
                 "intersection the file is for (DAIR-V2X intersection_loc); required with --bag, with --root the "
                 "root's only one by default");
  app.add_option("--lidar-id", a.lidar_id, "LiDAR id to save (with --root: the data set's lidar_id by default)");
  app.add_option("--topic", a.topic, "point-cloud topic in the bag")->capture_default_str();
  app.add_option("--world-frame", a.world_frame, "tf frame of the world")->capture_default_str();
  app.add_option("--sensor-frame", a.sensor_frame, "tf frame of the roadside LiDAR (the clouds' frame)")
      ->capture_default_str();
  app.add_option("--learning-rate", a.learning_rate, "floor of the per-sweep learning rate (1/sweeps of memory)")
      ->check(CLI::Range(1e-7, 1.0))
      ->capture_default_str();
  app.add_option("--fraction", a.fraction, "fraction of sweeps a cell's range must be occupied to be background")
      ->check(CLI::Range(1e-6, 1.0))
      ->capture_default_str();
  app.add_option("--min-sweeps", a.min_sweeps, "sweeps before anything is background")
      ->check(CLI::Range(1, 1000000))
      ->capture_default_str();
  app.add_option("--max-sweeps", a.max_sweeps, "learn at most this many sweeps (0: all)")
      ->check(CLI::Range(0L, 1000000000L))
      ->capture_default_str();
  if (const auto exit_code = dh_vlm::tools::parseCommandLine(app, argc, argv))
  {
    return *exit_code;
  }
  if (bag->count() == 0 && root->count() == 0)
  {
    std::cerr << "build_background: error: give --bag FILE (or --root DIR --format ...)\n";
    return dh_vlm::tools::kUsageError;
  }
  if (bag->count() > 0 && a.intersection.empty())
  {
    std::cerr << "build_background: error: --intersection is required with --bag (the bag does not name it)\n";
    return dh_vlm::tools::kUsageError;
  }
  try
  {
    BackgroundModelConfig config;
    config.learning_rate = a.learning_rate;
    config.background_fraction = a.fraction;
    config.min_sweeps = a.min_sweeps;
    BackgroundModel model(config);
    BackgroundIdentity identity;
    identity.intersection = a.intersection;
    identity.lidar_id = a.lidar_id;
    const Learned l = bag->count() > 0 ? learnBag(a, model, identity) : learnRoot(a, model, identity);
    model.setIdentity(identity);
    model.save(a.out);
    std::printf("build_background: %s: intersection %s, LiDAR %s, %ld sweeps (%.0f points each) learned\n",
                a.out.c_str(), identity.intersection.c_str(),
                identity.lidar_id.empty() ? "-" : identity.lidar_id.c_str(), l.sweeps, double(l.points) / l.sweeps);
    std::printf("modes: %zu active, %zu background; file %.1f MB\n", model.activeModes(), model.backgroundModes(),
                std::filesystem::file_size(a.out) / 1e6);
    const Eigen::Vector3d t = identity.sensor_to_world.translation();
    std::printf("sensor_to_world translation [%.3f, %.3f, %.3f]\n", t.x(), t.y(), t.z());
    printPoseSpread(identity.sensor_to_world, l.poses);
    if (l.sweeps < config.min_sweeps)
    {
      std::fprintf(stderr,
                   "build_background: warning: %ld sweeps < min_sweeps %d: nothing is background until more are "
                   "learned online\n",
                   l.sweeps, config.min_sweeps);
    }
  }
  catch (const std::exception& e)
  {
    std::cerr << "build_background: " << e.what() << std::endl;
    return 1;
  }
  return 0;
}
