// `ejecta render SCENE.toml --out DIR`: a synthetic shot with a known answer (render.hpp).
#include <iostream>
#include <memory>

#include "command.hpp"
#include "ejecta/core/progress.hpp"
#include "ejecta/render/particle_render.hpp"
#include "ejecta/render/render.hpp"

namespace {

struct Opts {
  std::string scene;
  std::string out;
};

const bool registered = ejecta::cli::register_command(
    {"render",
     "Render a synthetic shot with a known theta_c from an analytic curtain or particle "
     "snapshots (frames, shot.toml, truth.json)",
     20, [](CLI::App& sub) {
       auto opts = std::make_shared<Opts>();
       sub.footer(ejecta::cli::help_footer(
           "Renders both kinds of scene: an analytic curtain (a cone with a ray pattern of known "
           "theta_c, scenes/synthetic/*.toml) or particle snapshots (LIGGGHTS or `ejecta "
           "simulate` dumps drawn through the camera, scenes/particles/*.toml). A scene with a "
           "[particles] table is particles, any other an analytic curtain; truth.json holds the "
           "known theta_c (particles: the particle-based analysis of each snapshot).",
           {"ejecta render scenes/synthetic/default.toml --out results/default_shot",
            "ejecta render scenes/particles/liggghts_50k.toml --out results/liggghts_50k_frames"}));
       sub.add_option("SCENE", opts->scene,
                      "scene TOML: an analytic curtain (scenes/synthetic/default.toml) or, with a "
                      "[particles] table, particle snapshots (scenes/particles/liggghts_50k.toml)")
           ->required();
       sub.add_option("--out", opts->out, "output folder")->required();
       return std::function<int()>([opts] {
         if (ejecta::is_particle_scene(opts->scene)) {  // [particles]: particle_render.hpp
           const ejecta::ParticleScene ps = ejecta::load_particle_scene(opts->scene);
           std::unique_ptr<ejecta::Progress> bar;
           const ejecta::ParticleRenderSummary s = ejecta::render_particle_shot(
               ps, opts->out, [&bar](std::size_t done, std::size_t all) {
                 if (!bar) bar = std::make_unique<ejecta::Progress>("frames", all);
                 bar->update(done);
               });
           if (bar) bar->clear();  // the summary is the lines below
           std::cout << "rendered " << s.frames << " frames of \"" << ps.name
                     << "\" from particles (" << s.seconds_per_frame << " s per frame)\n"
                     << "  shot:  " << s.shot_toml.string() << "\n"
                     << "  truth: " << s.truth_json.string() << "\n";
           return ejecta::cli::kExitOk;
         }
         const ejecta::RenderScene scene = ejecta::load_render_scene(opts->scene);
         ejecta::Progress bar("frames", static_cast<std::size_t>(scene.frame_count));
         const ejecta::RenderSummary s = ejecta::render_shot(
             scene, opts->out, [&bar](std::size_t done, std::size_t) { bar.update(done); });
         bar.clear();  // the summary is the lines below
         std::cout << "rendered " << s.frames << " frames (" << s.bytes << " bytes) of \""
                   << scene.name << "\" (theta_c = " << scene.pattern.theta_c_rad << " rad)\n"
                   << "  shot:  " << s.shot_toml.string() << "\n"
                   << "  truth: " << s.truth_json.string() << "\n";
         return ejecta::cli::kExitOk;
       });
     }});

}  // namespace
