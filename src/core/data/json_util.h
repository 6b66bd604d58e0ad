// Internal helpers of the data readers: JSON file I/O and tolerant field access (numbers
// that may be strings, matrices of fixed shape) that name the file and field on every error.
#pragma once

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>

namespace dh_vlm
{
namespace data
{
namespace detail
{
using Json = nlohmann::json;

// Throws Error(path, "", ...) when the file is missing, unreadable or not valid JSON.
Json readJsonFile(const std::string& path);
// Creates parent directories; compact output (as the real data sets).
void writeJsonFile(const std::string& path, const Json& value);
void createParentDirs(const std::string& path);
bool fileExists(const std::string& path);

// Field path for messages: joinField("a", "b") = "a.b"; joinField("", "b") = "b".
std::string joinField(const std::string& parent, const std::string& key);
std::string indexField(const std::string& parent, std::size_t index);

// The member `key` of object j; throws Error(file, field, "missing") when absent or when j is not
// an object.
const Json& member(const Json& j, const std::string& key, const std::string& file, const std::string& parent);
bool hasMember(const Json& j, const std::string& key);

// A number given as a JSON number or a numeric string.
double toNumber(const Json& v, const std::string& file, const std::string& field);
int toInt(const Json& v, const std::string& file, const std::string& field);
// A string given as a JSON string or a number (integers printed without decimals).
std::string toString(const Json& v, const std::string& file, const std::string& field);
// Microseconds from a string or number of microseconds; a value with a decimal point and less
// than 1e11 is read as seconds.
std::int64_t toTimestampUs(const Json& v, const std::string& file, const std::string& field);

double numberAt(const Json& j, const std::string& key, const std::string& file, const std::string& parent);
std::string stringAt(const Json& j, const std::string& key, const std::string& file, const std::string& parent);
// Absent or null members give `fallback`.
std::string optionalStringAt(const Json& j, const std::string& key, const std::string& file, const std::string& parent,
                             const std::string& fallback = "");

// rows x cols matrix from a nested list ([[..],[..]]) or a flat list of rows*cols values
// (row-major). A 3x1 vector also accepts [x, y, z]. Throws Error(file, field, "expected RxC ...").
Eigen::MatrixXd toMatrix(const Json& v, int rows, int cols, const std::string& file, const std::string& field);

Json matrixToJson(const Eigen::MatrixXd& m);  // nested rows

}  // namespace detail
}  // namespace data
}  // namespace dh_vlm
