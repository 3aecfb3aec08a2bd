// `grove bench --study FILE`: parse and check a study, run its parts through bench::run, merge.
#include "tools/study.hpp"

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <regex>
#include <set>

#if __has_include(<toml++/toml.hpp>)
#include <toml++/toml.hpp>
#else
#include <toml++/toml.h>  // Debian 12's toml++ 3.3 names its header toml.h
#endif

#include <fmt/core.h>

#include "grove/grove.hpp"

namespace fs = std::filesystem;

namespace grove::study {

namespace {

using json = nlohmann::json;
using ojson = nlohmann::ordered_json;
using Lines = std::map<std::string, int>;

void progress(const std::string& msg) { fmt::print(stderr, "[study] {}\n", msg); }

// TOML -> JSON, remembering the line of every key so errors can point at it.
json toml_to_json(const toml::node& n, const std::string& path, Lines& lines, const std::string& file) {
    if (const auto* t = n.as_table()) {
        json out = json::object();
        for (auto&& [k, v] : *t) {
            const std::string key(k.str());
            const std::string p = path.empty() ? key : path + "." + key;
            lines[p] = static_cast<int>(k.source().begin.line ? k.source().begin.line : v.source().begin.line);
            out[key] = toml_to_json(v, p, lines, file);
        }
        return out;
    }
    if (const auto* a = n.as_array()) {
        json out = json::array();
        for (size_t i = 0; i < a->size(); ++i) {
            const std::string p = path + "[" + std::to_string(i) + "]";
            lines[p] = static_cast<int>((*a)[i].source().begin.line);
            out.push_back(toml_to_json((*a)[i], p, lines, file));
        }
        return out;
    }
    if (const auto* s = n.as_string()) return s->get();
    if (const auto* i = n.as_integer()) return i->get();
    if (const auto* f = n.as_floating_point()) return f->get();
    if (const auto* b = n.as_boolean()) return b->get();
    throw Error(file + ": " + path + " (line " + std::to_string(n.source().begin.line) +
                "): dates and times are not study values");
}

const std::vector<std::string> part_keys = {
    "name",    "description", "scenes",     "device",    "builders",   "variants",   "key_bits", "blocks",
    "kernels", "ray_types",   "modes",      "views",     "width",      "height",     "samples",  "warmup",
    "repeat",  "build_only",  "trace_only", "leaf_size", "ray_orders", "ploc_radius"};
const std::vector<std::string> study_keys = {"name", "description", "defaults", "parts"};

std::string join(const std::vector<std::string>& v, const char* sep = ", ") {
    std::string s;
    for (size_t i = 0; i < v.size(); ++i) s += (i ? sep : "") + v[i];
    return s;
}

// Reads values out of the study's JSON, naming the key (and its TOML line) in every error.
class Reader {
public:
    Reader(std::string file, const Lines* lines) : file_(std::move(file)), lines_(lines) {}

    std::string where(const std::string& path) const {
        std::string w = file_ + ": " + path;
        if (lines_)
            if (auto it = lines_->find(path); it != lines_->end() && it->second > 0)
                w += " (line " + std::to_string(it->second) + ")";
        return w;
    }
    [[noreturn]] void fail(const std::string& path, const std::string& msg) const {
        throw Error(where(path) + ": " + msg);
    }

    void check_keys(const json& obj, const std::string& path, const std::vector<std::string>& allowed) const {
        if (!obj.is_object()) fail(path, "expected a table");
        for (const auto& [k, _] : obj.items())
            if (std::find(allowed.begin(), allowed.end(), k) == allowed.end())
                fail(path.empty() ? k : path + "." + k, "unknown key (expected one of: " + join(allowed) + ")");
    }
    std::string string(const json& v, const std::string& path) const {
        if (!v.is_string()) fail(path, "expected a string");
        return v.get<std::string>();
    }
    // A string or a non-empty array of strings, each from `allowed` when that is given.
    std::vector<std::string> strings(const json& v, const std::string& path,
                                     const std::vector<std::string>& allowed = {}) const {
        std::vector<std::string> out;
        if (v.is_string()) {
            out.push_back(v.get<std::string>());
        } else if (v.is_array() && !v.empty()) {
            for (size_t i = 0; i < v.size(); ++i) out.push_back(string(v[i], path + "[" + std::to_string(i) + "]"));
        } else {
            fail(path, "expected a string or a non-empty array of strings");
        }
        if (!allowed.empty())
            for (size_t i = 0; i < out.size(); ++i)
                if (std::find(allowed.begin(), allowed.end(), out[i]) == allowed.end())
                    fail(v.is_array() ? path + "[" + std::to_string(i) + "]" : path,
                         "'" + out[i] + "' is not one of: " + join(allowed));
        std::set<std::string> seen;
        for (const auto& s : out)
            if (!seen.insert(s).second) fail(path, "'" + s + "' is listed twice");
        return out;
    }
    int integer(const json& v, const std::string& path, int64_t lo, int64_t hi) const {
        if (!v.is_number_integer()) fail(path, "expected an integer");
        const int64_t x = v.get<int64_t>();
        if (x < lo || x > hi) fail(path, fmt::format("{} is out of range [{}, {}]", x, lo, hi));
        return static_cast<int>(x);
    }
    // An integer or a non-empty array of integers in [lo, hi], each from `allowed` when given.
    std::vector<int> integers(const json& v, const std::string& path, int64_t lo, int64_t hi,
                              const std::vector<int>& allowed = {}) const {
        std::vector<int> out;
        if (v.is_array() && !v.empty()) {
            for (size_t i = 0; i < v.size(); ++i)
                out.push_back(integer(v[i], path + "[" + std::to_string(i) + "]", lo, hi));
        } else if (v.is_number_integer()) {
            out.push_back(integer(v, path, lo, hi));
        } else {
            fail(path, "expected an integer or a non-empty array of integers");
        }
        for (size_t i = 0; i < out.size(); ++i) {
            if (!allowed.empty() && std::find(allowed.begin(), allowed.end(), out[i]) == allowed.end()) {
                std::vector<std::string> names;
                for (int a : allowed) names.push_back(std::to_string(a));
                fail(path, fmt::format("{} is not one of: {}", out[i], join(names)));
            }
            if (std::count(out.begin(), out.end(), out[i]) > 1) fail(path, fmt::format("{} is listed twice", out[i]));
        }
        return out;
    }
    bool boolean(const json& v, const std::string& path) const {
        if (!v.is_boolean()) fail(path, "expected true or false");
        return v.get<bool>();
    }

private:
    std::string file_;
    const Lines* lines_;
};

// The standard scenes, read here from views.json: grove::standard_scene_names() ranges over
// a member of a temporary (src/io/scene.cpp) and can come back empty.
std::vector<std::string> standard_names() {
    std::vector<std::string> names;
    const auto dir = find_standard_scenes();
    if (!dir) return names;
    std::ifstream f(*dir + "/views.json");
    const json views = json::parse(f, nullptr, false);
    if (views.is_discarded() || !views.contains("scenes") || !views["scenes"].is_object()) return names;
    for (const auto& [name, _] : views["scenes"].items()) names.push_back(name);
    return names;
}

bool valid_generator_spec(const std::string& s) {
    static const std::regex re("^(terrain|soup|hairball):[0-9]+(:[0-9]+)?$");
    return std::regex_match(s, re);
}

// A scene spec is a generator, a file (relative to the working directory or to the study's
// folder) or a standard scene name; "standard" stands for every standard scene.
std::vector<std::string> resolve_scenes(const std::vector<std::string>& specs, const std::string& path,
                                        const std::string& study_file, const Reader& rd) {
    std::vector<std::string> out;
    const std::vector<std::string> standard = standard_names();
    const fs::path study_dir = fs::path(study_file).parent_path();
    for (size_t i = 0; i < specs.size(); ++i) {
        const std::string& s = specs[i];
        const std::string p = specs.size() > 1 ? path + "[" + std::to_string(i) + "]" : path;
        if (s == "standard") {
            if (standard.empty()) rd.fail(p, "'standard' needs the standard scene folder (set GROVE_SCENES)");
            out.insert(out.end(), standard.begin(), standard.end());
        } else if (s.find(':') != std::string::npos && s.find('/') == std::string::npos &&
                   (s.rfind("terrain:", 0) == 0 || s.rfind("soup:", 0) == 0 || s.rfind("hairball:", 0) == 0)) {
            if (!valid_generator_spec(s)) rd.fail(p, "bad generator spec '" + s + "' (expected KIND:TRIANGLES[:SEED])");
            out.push_back(s);
        } else if (std::find(standard.begin(), standard.end(), s) != standard.end()) {
            out.push_back(s);
        } else if (fs::exists(s)) {
            out.push_back(s);
        } else if (!study_dir.empty() && fs::exists(study_dir / s)) {
            out.push_back((study_dir / s).string());
        } else {
            rd.fail(p, "scene '" + s + "' is not a generator spec, a file or a standard scene" +
                           (standard.empty() ? std::string(" (no standard scene folder: set GROVE_SCENES)")
                                             : " (standard: " + join(standard) + ")"));
        }
    }
    std::set<std::string> seen;
    for (const auto& s : out)
        if (!seen.insert(s).second) rd.fail(path, "scene '" + s + "' is listed twice");
    return out;
}

Part parse_part(const json& part, const json& defaults, size_t index, const std::string& file, const Reader& rd) {
    const std::string ppath = "parts[" + std::to_string(index) + "]";
    rd.check_keys(part, ppath, part_keys);
    Part p;
    p.name = part.contains("name") ? rd.string(part["name"], ppath + ".name") : "part" + std::to_string(index + 1);
    if (p.name.empty()) rd.fail(ppath + ".name", "must not be empty");
    if (part.contains("description")) p.description = rd.string(part["description"], ppath + ".description");

    // A key's value comes from the part, else from [defaults]; errors name where it came from.
    auto get = [&](const std::string& key) -> std::pair<const json*, std::string> {
        if (part.contains(key)) return {&part[key], ppath + "." + key};
        if (defaults.contains(key)) return {&defaults[key], "defaults." + key};
        return {nullptr, ""};
    };
    bench::Options& o = p.options;
    if (auto [v, k] = get("scenes"); v) o.scenes = resolve_scenes(rd.strings(*v, k), k, file, rd);
    if (auto [v, k] = get("device"); v) {
        const auto d = rd.strings(*v, k, {"cpu", "cuda", "gpu", "auto"});
        if (d.size() != 1) rd.fail(k, "expected one device");
        o.device = d[0];
        p.where["device"] = rd.where(k);
    }
    if (auto [v, k] = get("builders"); v) o.builders = rd.strings(*v, k, {"lbvh", "sah", "sbvh", "ploc", "hploc"});
    if (auto [v, k] = get("variants"); v) o.variants = rd.strings(*v, k, {"baseline", "shared", "fused"});
    if (auto [v, k] = get("key_bits"); v) o.key_bits = rd.integers(*v, k, 30, 63, {30, 63});
    if (auto [v, k] = get("ploc_radius"); v) o.ploc_radii = rd.integers(*v, k, 1, ploc_max_radius);
    if (auto [v, k] = get("blocks"); v) o.block_counts = rd.integers(*v, k, 0, 1 << 24);
    if (auto [v, k] = get("kernels"); v) {
        o.kernels = rd.strings(*v, k);
        if (o.kernels.size() > 1 && std::count(o.kernels.begin(), o.kernels.end(), "all"))
            rd.fail(k, "'all' stands alone");
        p.where["kernels"] = rd.where(k);
    }
    if (auto [v, k] = get("ray_types"); v) o.ray_types = rd.strings(*v, k, {"primary", "ao", "diffuse"});
    if (auto [v, k] = get("modes"); v) o.modes = rd.strings(*v, k, {"same", "fresh"});
    if (auto [v, k] = get("ray_orders"); v) o.ray_orders = rd.strings(*v, k, {"unsorted", "sorted", "tiled"});
    if (auto [v, k] = get("views"); v) o.max_views = rd.integer(*v, k, 0, 1000);
    if (auto [v, k] = get("width"); v) o.width = rd.integer(*v, k, 1, 16384);
    if (auto [v, k] = get("height"); v) o.height = rd.integer(*v, k, 1, 16384);
    if (auto [v, k] = get("samples"); v) o.samples = rd.integer(*v, k, 1, 4096);
    if (auto [v, k] = get("warmup"); v) o.warmup = rd.integer(*v, k, 0, 100000);
    if (auto [v, k] = get("repeat"); v) o.repeat = rd.integer(*v, k, 1, 100000);
    if (auto [v, k] = get("build_only"); v) o.build_only = rd.boolean(*v, k);
    if (auto [v, k] = get("trace_only"); v) o.trace_only = rd.boolean(*v, k);
    if (auto [v, k] = get("leaf_size"); v) o.leaf_size = rd.integer(*v, k, 1, max_leaf_size_limit);
    if (o.build_only && o.trace_only) rd.fail(ppath, "build_only and trace_only are both true");
    return p;
}

}  // namespace

Study parse(const json& doc, const std::string& file, const Lines* lines) {
    const Reader rd(file, lines);
    rd.check_keys(doc, "", study_keys);
    Study s;
    s.file = file;
    s.name = doc.contains("name") ? rd.string(doc["name"], "name") : fs::path(file).stem().string();
    static const std::regex name_re("^[A-Za-z0-9_.-]+$");
    if (!std::regex_match(s.name, name_re))
        rd.fail("name", "'" + s.name + "' must be letters, digits, '_', '.' or '-'");
    if (doc.contains("description")) s.description = rd.string(doc["description"], "description");
    const json defaults = doc.contains("defaults") ? doc["defaults"] : json::object();
    if (doc.contains("defaults")) {
        std::vector<std::string> keys(part_keys.begin() + 2, part_keys.end());  // not name, description
        rd.check_keys(defaults, "defaults", keys);
    }
    if (!doc.contains("parts")) rd.fail("parts", "missing: a study needs at least one part");
    const json& parts = doc["parts"];
    if (!parts.is_array() || parts.empty()) rd.fail("parts", "expected a non-empty array of tables ([[parts]])");
    for (size_t i = 0; i < parts.size(); ++i) {
        s.parts.push_back(parse_part(parts[i], defaults, i, file, rd));
        for (size_t j = 0; j + 1 < s.parts.size(); ++j)
            if (s.parts[j].name == s.parts.back().name)
                rd.fail("parts[" + std::to_string(i) + "].name",
                        "'" + s.parts.back().name + "' is also the name of parts[" + std::to_string(j) + "]");
    }
    return s;
}

Study load(const std::string& path) {
    if (!fs::exists(path)) throw Error(path + ": no such study file");
    const std::string ext = fs::path(path).extension().string();
    if (ext == ".json") {
        std::ifstream f(path);
        json doc;
        try {
            doc = json::parse(f);
        } catch (const json::parse_error& e) {
            throw Error(path + ": " + e.what());
        }
        return parse(doc, path);
    }
    if (ext != ".toml") throw Error(path + ": a study file is .toml or .json");
    toml::table tbl;
    try {
        tbl = toml::parse_file(path);
    } catch (const toml::parse_error& e) {
        throw Error(fmt::format("{} (line {}): {}", path, e.source().begin.line, e.description()));
    }
    Lines lines;
    const json doc = toml_to_json(tbl, "", lines, path);
    return parse(doc, path, &lines);
}

void select(Study& s, const Overrides& o, const std::vector<std::string>& only) {
    if (!only.empty()) {
        std::vector<Part> kept;
        for (const auto& name : only) {
            auto it = std::find_if(s.parts.begin(), s.parts.end(), [&](const Part& p) { return p.name == name; });
            if (it == s.parts.end()) {
                std::vector<std::string> names;
                for (const auto& p : s.parts) names.push_back(p.name);
                throw Error(s.file + ": no part named '" + name + "' (parts: " + join(names) + ")");
            }
            kept.push_back(*it);
        }
        s.parts = kept;
    }
    for (Part& p : s.parts) {
        bench::Options& b = p.options;
        if (o.device) {
            b.device = *o.device;
            p.where["device"] = "--device";
        }
        if (o.warmup) b.warmup = *o.warmup;
        if (o.repeat) b.repeat = *o.repeat;
        if (o.max_views) b.max_views = *o.max_views;
        if (o.width) b.width = *o.width;
        if (o.height) b.height = *o.height;
        if (o.samples) b.samples = *o.samples;
        // Slices keep the part's own order.
        const auto slice = [&](std::vector<std::string>& have, const std::vector<std::string>& want, const char* what,
                               const char* flag) {
            if (want.empty()) return;
            if (have.size() == 1 && have[0] == "all" && std::string(what) == "kernel") {
                have = want;  // names are checked against the device's kernels before anything runs
            } else {
                for (const auto& w : want)
                    if (std::find(have.begin(), have.end(), w) == have.end())
                        throw Error(std::string(flag) + ": part '" + p.name + "' of " + s.file + " has no " + what + " '" +
                                    w + "' (it has " + join(have) + ")");
                std::vector<std::string> kept;
                for (const auto& h : have)
                    if (std::find(want.begin(), want.end(), h) != want.end()) kept.push_back(h);
                have = kept;
            }
            p.where[std::string(what) + "s"] = flag;
        };
        slice(b.builders, o.builders, "builder", "--builder");
        slice(b.kernels, o.kernels, "kernel", "--kernel");
        slice(b.ray_types, o.ray_types, "ray type", "--rays");
        slice(b.modes, o.modes, "mode", "--mode");
    }
}

ojson describe(const Part& p) {
    const bench::Options& o = p.options;
    auto opt_int = [](int v, int unset) { return v == unset ? ojson(nullptr) : ojson(v); };
    return {{"name", p.name},
            {"description", p.description},
            {"scenes", o.scenes},
            {"device", o.device},
            {"builders", o.builders},
            {"variants", o.variants},
            {"key_bits", o.key_bits},
            {"ploc_radius", o.ploc_radii},
            {"blocks", o.block_counts},
            {"kernels", o.kernels},
            {"ray_types", o.ray_types},
            {"modes", o.modes},
            {"ray_orders", o.ray_orders},
            {"views", o.max_views},
            {"width", opt_int(o.width, 0)},
            {"height", opt_int(o.height, 0)},
            {"samples", o.samples},
            {"warmup", opt_int(o.warmup, -1)},
            {"repeat", opt_int(o.repeat, -1)},
            {"build_only", o.build_only},
            {"trace_only", o.trace_only},
            {"leaf_size", o.leaf_size}};
}

std::string default_results_path(const Study& s) { return s.name + "-results.json"; }

ojson run(const Study& s, const std::string& json_path) {
    // One results file describes one backend: resolve every part's device (and kernels) first,
    // so a mistake in the last part fails before the first one runs.
    std::string backend;
    for (const Part& p : s.parts) {
        const auto dev_where =
            p.where.count("device") ? p.where.at("device") : s.file + ": " + p.name + " (default device)";
        const Device d = parse_device(p.options.device);
        if (d == Device::cuda && !cuda_available())
            throw Error(dev_where + ": device '" + p.options.device +
                        "' needs CUDA, which this build or machine lacks");
        const std::string b = to_string(d);
        if (backend.empty()) backend = b;
        if (b != backend)
            throw Error(dev_where + ": part '" + p.name + "' runs on " + b + " but an earlier part on " + backend +
                        " (one results file holds one device)");
        const auto& k = p.options.kernels;
        if (!k.empty() && !(k.size() == 1 && k[0] == "all")) {
            const std::vector<std::string> avail = kernel_names(d);
            for (const auto& name : k)
                if (std::find(avail.begin(), avail.end(), name) == avail.end())
                    throw Error(p.where.at("kernels") + ": unknown kernel '" + name + "' on " + b +
                                " (available: " + join(avail) + ")");
        }
    }

    ojson out;
    ojson study = {{"name", s.name},    {"file", s.file},   {"description", s.description},
                   {"complete", false}, {"elapsed_s", 0.0}, {"parts", ojson::array()}};
    const auto t_study = std::chrono::steady_clock::now();
    std::set<int> warmups, repeats;
    for (size_t i = 0; i < s.parts.size(); ++i) {
        const Part& p = s.parts[i];
        const bench::Options& o = p.options;
        std::string what = fmt::format("{} scene(s)", o.scenes.empty() ? 1 : o.scenes.size());
        if (!o.trace_only) {
            std::vector<std::string> bits;
            for (int b : o.key_bits) bits.push_back(std::to_string(b));
            what += fmt::format(", builds {} {} {}-bit, {} block count(s)", join(o.builders, "/"),
                                join(o.variants, "/"), join(bits, "/"), std::max<size_t>(1, o.block_counts.size()));
        }
        if (!o.build_only) what += fmt::format(", traces {} {}", join(o.ray_types, "/"), join(o.modes, "/"));
        progress(fmt::format("part {}/{} '{}': {}", i + 1, s.parts.size(), p.name, what));
        const auto t0 = std::chrono::steady_clock::now();
        bench::Options run_opt = o;
        run_opt.json_path.clear();
        // The file holds the finished parts plus this one's records so far (marked incomplete),
        // rewritten after every record: a part cut off by a time limit keeps what it measured.
        const auto merged = [&](const ojson& r, bool part_done) {
            ojson m = out;
            if (i == 0) {
                m["schema"] = r["schema"];
                m["schema_version"] = r["schema_version"];
                m["meta"] = r["meta"];
                m["build"] = ojson::array();
                m["trace"] = ojson::array();
            }
            const auto& proto = r["meta"]["protocol"];
            std::set<int> w = warmups, rp = repeats;
            w.insert(proto["warmup"].get<int>());
            rp.insert(proto["repeat"].get<int>());
            for (auto rec : r["build"]) {
                rec["part"] = p.name;
                m["build"].push_back(rec);
            }
            for (auto rec : r["trace"]) {
                rec["part"] = p.name;
                m["trace"].push_back(rec);
            }
            const double now = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
            ojson d = describe(p);
            d["protocol"] = {{"warmup", proto["warmup"]}, {"repeat", proto["repeat"]}};
            d["build_records"] = r["build"].size();
            d["trace_records"] = r["trace"].size();
            d["elapsed_s"] = now;
            d["complete"] = part_done;
            ojson st = study;
            st["parts"].push_back(d);
            st["complete"] = part_done && i + 1 == s.parts.size();
            st["elapsed_s"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_study).count();
            // Parts may differ in protocol: meta.protocol keeps a value only where all parts agree.
            m["meta"]["protocol"]["warmup"] = w.size() == 1 ? ojson(*w.begin()) : ojson(nullptr);
            m["meta"]["protocol"]["repeat"] = rp.size() == 1 ? ojson(*rp.begin()) : ojson(nullptr);
            m["meta"]["complete"] = st["complete"];
            m["meta"]["study"] = st;
            return m;
        };
        ojson r = bench::run(run_opt, [&](const ojson& so_far) {
            if (!json_path.empty()) bench::write_json_file(json_path, merged(so_far, false));
        });
        out = merged(r, true);
        study = out["meta"]["study"];  // the finished parts
        const auto& proto = r["meta"]["protocol"];
        warmups.insert(proto["warmup"].get<int>());
        repeats.insert(proto["repeat"].get<int>());
        const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        progress(fmt::format("part {}/{} '{}' done in {:.1f} s: {} build and {} trace records", i + 1, s.parts.size(),
                             p.name, elapsed, r["build"].size(), r["trace"].size()));
        if (!json_path.empty()) bench::write_json_file(json_path, out);
    }
    if (!json_path.empty()) progress("wrote " + json_path);
    return out;
}

}  // namespace grove::study
