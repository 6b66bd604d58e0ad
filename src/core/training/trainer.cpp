// The shared optimiser loop (trainer.h).
#include "dh_vlm/training/trainer.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <numeric>
#include <random>
#include <sstream>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "dh_vlm/common/error.h"
#include <torch/nn/utils.h>
#include <torch/serialize.h>
#include <torch/nn/functional.h>
#include <torch/optim.h>

namespace dh_vlm
{
namespace training
{
namespace fs = std::filesystem;

namespace
{
std::string shapeText(const torch::Tensor& t)
{
  std::string s = "[";
  for (int64_t i = 0; i < t.dim(); ++i)
    s += (i ? ", " : "") + std::to_string(t.size(i));
  return s + "]";
}

// Keeps the header and the rows whose first column (the step) is <= last_step.
void truncateCsv(const std::string& path, int64_t last_step)
{
  std::ifstream in(path);
  if (!in)
    return;
  std::vector<std::string> keep;
  std::string line;
  bool header = true;
  while (std::getline(in, line))
  {
    if (header || std::stoll(line.substr(0, line.find(','))) <= last_step)
      keep.push_back(line);
    header = false;
  }
  in.close();
  std::ofstream out(path, std::ios::trunc);
  for (const auto& l : keep)
    out << l << "\n";
}

// Columns of a CSV by name: (step, value) series for the named column.
std::vector<std::pair<int64_t, double>> readCsvColumn(const std::string& path, const std::string& column)
{
  std::vector<std::pair<int64_t, double>> out;
  std::ifstream in(path);
  std::string line;
  if (!std::getline(in, line))
    return out;
  std::vector<std::string> names;
  {
    std::stringstream ss(line);
    std::string c;
    while (std::getline(ss, c, ','))
      names.push_back(c);
  }
  const auto it = std::find(names.begin(), names.end(), column);
  if (it == names.end())
    return out;
  const size_t col = static_cast<size_t>(it - names.begin());
  while (std::getline(in, line))
  {
    std::stringstream ss(line);
    std::string c;
    std::vector<std::string> cells;
    while (std::getline(ss, c, ','))
      cells.push_back(c);
    if (cells.size() > col)
      out.emplace_back(std::stoll(cells[0]), std::stod(cells[col]));
  }
  return out;
}

std::string fmtDuration(double s)
{
  const int64_t t = static_cast<int64_t>(std::max(0.0, s));
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%ld:%02ld:%02ld", static_cast<long>(t / 3600), static_cast<long>((t / 60) % 60),
                static_cast<long>(t % 60));
  return buf;
}
}  // namespace

Trainer::Trainer(std::vector<NamedTensor> params, StageConfig config, std::string out_dir)
    : params_(std::move(params)), config_(std::move(config)), out_(std::move(out_dir))
{
  if (params_.empty())
    throw Error(out_, "params", "the stage has no trainable tensors");
  std::vector<torch::Tensor> tensors;
  for (const auto& p : params_)
  {
    if (!p.tensor.requires_grad())
      throw Error(out_, p.name, "is not trainable (requires_grad off)");
    tensors.push_back(p.tensor);
  }
  torch::optim::AdamWOptions o(config_.learning_rate);
  o.betas({config_.beta1, config_.beta2}).eps(config_.eps).weight_decay(config_.weight_decay);
  optimizer_ = std::make_unique<torch::optim::AdamW>(tensors, o);
  fs::create_directories(out_);
  start_ = window_start_ = std::chrono::steady_clock::now();
  tty_ = isatty(STDERR_FILENO) != 0;
}

Trainer::~Trainer() = default;

std::vector<size_t> Trainer::batchIndices(int64_t step, size_t n) const
{
  if (n == 0)
    throw Error(out_, "data", "no training items");
  std::vector<size_t> out;
  int64_t cached_epoch = -1;
  std::vector<size_t> perm;
  for (int64_t i = 0; i < config_.batch_size; ++i)
  {
    const int64_t pos = step * config_.batch_size + i;
    const int64_t epoch = pos / static_cast<int64_t>(n);
    if (epoch != cached_epoch)
    {
      perm.resize(n);
      std::iota(perm.begin(), perm.end(), size_t{0});
      std::mt19937_64 rng(config_.seed * 0x9E3779B97F4A7C15ull + static_cast<uint64_t>(epoch) + 1);
      std::shuffle(perm.begin(), perm.end(), rng);
      cached_epoch = epoch;
    }
    out.push_back(perm[static_cast<size_t>(pos % static_cast<int64_t>(n))]);
  }
  return out;
}

int64_t Trainer::epochOf(int64_t step, size_t n) const
{
  return step * config_.batch_size / static_cast<int64_t>(std::max<size_t>(n, 1));
}

bool Trainer::validationDue(size_t n) const
{
  if (step_ >= config_.steps)
    return true;
  if (stop_at_ > 0 && step_ >= stop_at_)
    return false;
  if (config_.validate_every > 0 && step_ % config_.validate_every == 0)
    return true;
  return step_ > 0 && epochOf(step_, n) != epochOf(step_ - 1, n);
}

void Trainer::update(const torch::Tensor& loss, const std::map<std::string, double>& parts, int64_t tokens)
{
  const double value = loss.item<double>();
  if (!std::isfinite(value))
    throw Error(out_, "step " + std::to_string(step_), "loss is not finite (" + std::to_string(value) + ")");
  const double lr = learningRateAt(config_, step_);
  for (auto& g : optimizer_->param_groups())
    static_cast<torch::optim::AdamWOptions&>(g.options()).lr(lr);
  optimizer_->zero_grad();
  loss.backward();
  std::vector<torch::Tensor> tensors;
  for (const auto& p : params_)
    tensors.push_back(p.tensor);
  double grad_norm = 0.0;
  if (config_.grad_clip > 0)
    grad_norm = torch::nn::utils::clip_grad_norm_(tensors, config_.grad_clip);
  else
  {
    double sq = 0.0;
    for (const auto& t : tensors)
      if (t.grad().defined())
        sq += t.grad().pow(2).sum().item<double>();
    grad_norm = std::sqrt(sq);
  }
  optimizer_->step();
  ++step_;

  window_loss_ += value;
  ++window_steps_;
  window_tokens_ += tokens;
  const auto now = std::chrono::steady_clock::now();
  const double window_s = std::chrono::duration<double>(now - window_start_).count();
  const double tokens_per_s = window_s > 0 ? static_cast<double>(window_tokens_) / window_s : 0.0;
  if (part_names_.empty())
    for (const auto& kv : parts)
      part_names_.push_back(kv.first);
  const std::string log = out_ + "/log.csv";
  const bool fresh = !fs::exists(log);
  if (step_ % config_.log_every == 0 || step_ == config_.steps || step_ == start_step_ + 1)
  {
    std::ofstream out(log, std::ios::app);
    if (fresh)
    {
      out << "step,items,lr,loss";
      for (const auto& n : part_names_)
        out << "," << n;
      out << ",grad_norm,tokens_per_s,elapsed_s\n";
    }
    const double elapsed = elapsed_before_ + std::chrono::duration<double>(now - start_).count();
    out << step_ << "," << (step_ - 1) * config_.batch_size << "," << std::setprecision(6) << lr << ","
        << std::setprecision(8) << window_loss_ / static_cast<double>(window_steps_);
    for (const auto& n : part_names_)
    {
      auto it = parts.find(n);
      out << "," << (it == parts.end() ? 0.0 : it->second);
    }
    out << "," << grad_norm << "," << tokens_per_s << "," << elapsed << "\n";
    progress(window_loss_ / static_cast<double>(window_steps_), tokens_per_s);
    window_loss_ = 0.0;
    window_steps_ = 0;
    window_tokens_ = 0;
    window_start_ = now;
  }
  if (step_ % config_.checkpoint_every == 0 || step_ == config_.steps || step_ == stop_at_)
  {
    saveCheckpoint();
    writeLossCurve();
  }
}

void Trainer::progress(double loss, double tokens_per_s) const
{
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  const int64_t done = step_ - start_step_;
  const double eta = done > 0 ? elapsed / static_cast<double>(done) * static_cast<double>(config_.steps - step_) : 0;
  const int width = 24;
  const int filled = static_cast<int>(width * step_ / std::max<int64_t>(config_.steps, 1));
  std::ostringstream s;
  s << "[stage " << config_.stage << "] " << std::string(static_cast<size_t>(filled), '#')
    << std::string(static_cast<size_t>(width - filled), '.') << " step " << step_ << "/" << config_.steps << " loss "
    << std::fixed << std::setprecision(4) << loss << " lr " << std::scientific << std::setprecision(2)
    << learningRateAt(config_, std::min(step_, config_.steps - 1)) << std::fixed << std::setprecision(0) << " tok/s "
    << tokens_per_s << " ETA " << fmtDuration(eta);
  if (tty_)
    std::cerr << "\r" << s.str() << std::flush;
  else
    std::cerr << s.str() << "\n";
}

void Trainer::logValidation(const std::map<std::string, double>& metrics)
{
  const std::string path = out_ + "/val.csv";
  const bool fresh = !fs::exists(path);
  if (val_names_.empty())
    for (const auto& kv : metrics)
      val_names_.push_back(kv.first);
  std::ofstream out(path, std::ios::app);
  if (fresh)
  {
    out << "step,items";
    for (const auto& n : val_names_)
      out << "," << n;
    out << "\n";
  }
  out << step_ << "," << (step_ > 0 ? (step_ - 1) * config_.batch_size : 0);
  std::ostringstream line;
  for (const auto& n : val_names_)
  {
    auto it = metrics.find(n);
    const double v = it == metrics.end() ? 0.0 : it->second;
    out << "," << std::setprecision(8) << v;
    line << " " << n << " " << std::setprecision(4) << v;
  }
  out << "\n";
  std::cerr << (tty_ ? "\n" : "") << "[stage " << config_.stage << "] validation at step " << step_ << ":" << line.str()
            << "\n";
}

void Trainer::saveCheckpoint() const
{
  const fs::path dir = fs::path(out_) / "checkpoint";
  const fs::path tmp = fs::path(out_) / "checkpoint.tmp";
  fs::remove_all(tmp);
  fs::create_directories(tmp);
  torch::serialize::OutputArchive params;
  nlohmann::json names = nlohmann::json::array();
  for (const auto& p : params_)
  {
    params.write(p.name, p.tensor.detach());
    names.push_back({{"name", p.name}, {"shape", shapeText(p.tensor)}});
  }
  params.save_to((tmp / "params.pt").string());
  torch::save(*optimizer_, (tmp / "optimizer.pt").string());
  const double elapsed =
      elapsed_before_ + std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  nlohmann::json state = {
      {"step", step_},        {"stage", config_.stage}, {"steps", config_.steps}, {"batch_size", config_.batch_size},
      {"seed", config_.seed}, {"elapsed_s", elapsed},   {"tensors", names}};
  std::ofstream((tmp / "state.json").string()) << state.dump(1) << "\n";
  fs::remove_all(dir);
  fs::rename(tmp, dir);
}

void Trainer::resume()
{
  const fs::path dir = fs::path(out_) / "checkpoint";
  const std::string state_path = (dir / "state.json").string();
  std::ifstream in(state_path);
  if (!in)
    throw Error(state_path, "", "no checkpoint to resume from");
  nlohmann::json state;
  try
  {
    in >> state;
  }
  catch (const std::exception& e)
  {
    throw Error(state_path, "", std::string("not valid JSON: ") + e.what());
  }
  if (state.value("stage", 0) != config_.stage || state.value("batch_size", 0) != config_.batch_size ||
      state.value("seed", uint64_t{0}) != config_.seed)
    throw Error(state_path, "stage", "checkpoint of another stage, batch size or seed than this run's config");
  const auto& names = state.at("tensors");
  if (names.size() != params_.size())
    throw Error(
        state_path, "tensors",
        "holds " + std::to_string(names.size()) + " tensors, this stage trains " + std::to_string(params_.size()));
  torch::serialize::InputArchive archive;
  archive.load_from((dir / "params.pt").string());
  torch::NoGradGuard ng;
  for (size_t i = 0; i < params_.size(); ++i)
  {
    const std::string name = names[i].at("name").get<std::string>();
    if (name != params_[i].name || names[i].at("shape").get<std::string>() != shapeText(params_[i].tensor))
      throw Error(state_path, name, "is not " + params_[i].name + " " + shapeText(params_[i].tensor));
    torch::Tensor t;
    archive.read(name, t);
    params_[i].tensor.copy_(t);
  }
  torch::load(*optimizer_, (dir / "optimizer.pt").string());
  step_ = start_step_ = state.at("step").get<int64_t>();
  elapsed_before_ = state.value("elapsed_s", 0.0);
  truncateCsv(out_ + "/log.csv", step_);
  truncateCsv(out_ + "/val.csv", step_);
  start_ = window_start_ = std::chrono::steady_clock::now();
}

double Trainer::recentLoss() const
{
  const auto rows = readCsvColumn(out_ + "/log.csv", "loss");
  return rows.empty() ? std::nan("") : rows.back().second;
}

void Trainer::writeLossCurve() const
{
  std::vector<std::pair<std::string, std::vector<std::pair<int64_t, double>>>> series;
  series.emplace_back("train loss", readCsvColumn(out_ + "/log.csv", "loss"));
  auto val = readCsvColumn(out_ + "/val.csv", "loss");
  if (!val.empty())
    series.emplace_back("validation loss", std::move(val));
  writeCurvePng(out_ + "/loss.png", "stage " + std::to_string(config_.stage) + " loss", series);
}

void writeCurvePng(const std::string& path, const std::string& title,
                   const std::vector<std::pair<std::string, std::vector<std::pair<int64_t, double>>>>& series)
{
  const int w = 800, h = 500, left = 70, right = 20, top = 40, bottom = 50;
  cv::Mat img(h, w, CV_8UC3, cv::Scalar(255, 255, 255));
  double x0 = 1e300, x1 = -1e300, y0 = 1e300, y1 = -1e300;
  bool positive = true;
  for (const auto& s : series)
    for (const auto& p : s.second)
    {
      if (!std::isfinite(p.second))
        continue;
      x0 = std::min(x0, static_cast<double>(p.first));
      x1 = std::max(x1, static_cast<double>(p.first));
      y0 = std::min(y0, p.second);
      y1 = std::max(y1, p.second);
      positive = positive && p.second > 0;
    }
  cv::putText(img, title, {left, 25}, cv::FONT_HERSHEY_SIMPLEX, 0.6, {0, 0, 0}, 1, cv::LINE_AA);
  cv::rectangle(img, {left, top}, {w - right, h - bottom}, {0, 0, 0}, 1);
  if (x0 <= x1)
  {
    auto fy = [&](double v) { return positive ? std::log10(v) : v; };
    double ly0 = fy(y0), ly1 = fy(y1);
    if (ly1 - ly0 < 1e-9)
    {
      ly0 -= 0.5;
      ly1 += 0.5;
    }
    if (x1 - x0 < 1e-9)
      x1 = x0 + 1;
    auto px = [&](double x) { return left + static_cast<int>((x - x0) / (x1 - x0) * (w - left - right)); };
    auto py = [&](double y) { return h - bottom - static_cast<int>((fy(y) - ly0) / (ly1 - ly0) * (h - top - bottom)); };
    const cv::Scalar colours[] = {{200, 80, 30}, {30, 30, 220}, {40, 160, 40}};
    for (size_t i = 0; i < series.size(); ++i)
    {
      std::vector<cv::Point> pts;
      for (const auto& p : series[i].second)
        if (std::isfinite(p.second))
          pts.emplace_back(px(static_cast<double>(p.first)), py(p.second));
      const cv::Scalar c = colours[i % 3];
      if (pts.size() > 1)
        cv::polylines(img, pts, false, c, 2, cv::LINE_AA);
      for (const auto& p : pts)
        if (pts.size() < 50)
          cv::circle(img, p, 3, c, -1, cv::LINE_AA);
      cv::putText(img, series[i].first, {w - right - 200, top + 20 + 20 * static_cast<int>(i)},
                  cv::FONT_HERSHEY_SIMPLEX, 0.5, c, 1, cv::LINE_AA);
    }
    char buf[64];
    for (int t = 0; t <= 4; ++t)
    {
      const double ly = ly0 + (ly1 - ly0) * t / 4.0;
      const double v = positive ? std::pow(10.0, ly) : ly;
      std::snprintf(buf, sizeof(buf), "%.3g", v);
      const int y = h - bottom - static_cast<int>((ly - ly0) / (ly1 - ly0) * (h - top - bottom));
      cv::putText(img, buf, {5, y + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.4, {0, 0, 0}, 1, cv::LINE_AA);
      const double xv = x0 + (x1 - x0) * t / 4.0;
      std::snprintf(buf, sizeof(buf), "%.0f", xv);
      cv::putText(img, buf, {px(xv) - 10, h - bottom + 18}, cv::FONT_HERSHEY_SIMPLEX, 0.4, {0, 0, 0}, 1, cv::LINE_AA);
    }
    cv::putText(img, positive ? "step (loss on a log scale)" : "step", {w / 2 - 80, h - 12}, cv::FONT_HERSHEY_SIMPLEX,
                0.5, {0, 0, 0}, 1, cv::LINE_AA);
  }
  if (!cv::imwrite(path, img))
    throw Error(path, "", "cannot write the PNG");
}

}  // namespace training
}  // namespace dh_vlm
