// A C++ task against the C headers only: hold the tip link at a height.
//
// Reference form, one row: J = e_zᵀ J_p(tip origin) (the z row of the tip's
// position Jacobian, from the host's Jacobian service), ẋ = gain (z* − z).
// Params, read through the host's param_f64 service: gain (1/s, required),
// height (z*, metres, base frame, required).
//
// What C++ changes against the C example (examples/c_posture):
// - exceptions must never cross the C boundary: every entry point catches
//   everything and returns PS_ERR_PANIC with a message (the host then drops
//   the task or stops safely, per the stack's on_error);
// - the instance owns std::vector workspaces sized in create, so update
//   allocates nothing (std::vector::data() is a plain pointer);
// - the table is a C++ aggregate with C linkage (extern "C").
//
// Build: c++ -std=c++17 -shared -fPIC -O2 -I ../../core/abi/include -o libheight_cpp.so height.cpp

#include "priostack_plugin.h"

#include <cmath>
#include <cstring>
#include <exception>
#include <new>
#include <stdexcept>
#include <vector>

namespace {

class Height {
  public:
    Height(const PsCreateInfo &info) : dof_(info.dof), tip_(info.tip_link), jac_(3 * info.dof) {
        if (info.param_f64 == nullptr || info.param_f64(info.params, ps_str("gain"), &gain_) != PS_OK)
            throw std::invalid_argument("height_cpp: params need a number `gain`");
        if (info.param_f64(info.params, ps_str("height"), &height_) != PS_OK)
            throw std::invalid_argument("height_cpp: params need a number `height`");
        if (!std::isfinite(gain_) || gain_ <= 0.0)
            throw std::invalid_argument("height_cpp: `gain` must be finite and > 0");
        if (!std::isfinite(height_)) throw std::invalid_argument("height_cpp: `height` must be finite");
    }

    PsStatus update(const PsContext &ctx, PsTaskOutput &out, PsErrorBuf err) noexcept {
        if (ctx.links <= tip_ || ctx.jacobian == nullptr) {
            ps_set_error(err, "height_cpp: no tip frame or no Jacobian service");
            return PS_ERR_INPUT;
        }
        const PsFrame &tip = ctx.frames[tip_];
        PsMatrixMut view{jac_.data(), 3, dof_, dof_, 1};
        if (ctx.jacobian(ctx.host, tip_, tip.position, view) != PS_OK) {
            ps_set_error(err, "height_cpp: the Jacobian service refused the tip");
            return PS_ERR_INPUT;
        }
        for (uint32_t c = 0; c < dof_; c++)
            out.jacobian.ptr[c * out.jacobian.col_stride] = jac_[2 * dof_ + c];
        double e = height_ - tip.position[2];
        out.reference.ptr[0] = gain_ * e;
        out.activation.ptr[0] = 1.0;
        out.rows = 1;
        out.residual = std::fabs(e);
        return PS_OK;
    }

  private:
    uint32_t dof_;
    uint32_t tip_;
    double gain_ = 0.0;
    double height_ = 0.0;
    std::vector<double> jac_;
};

extern "C" PsStatus height_create(const PsCreateInfo *info, PsTaskShape *shape, void **instance,
                                  PsErrorBuf err) {
    try {
        if (info->struct_size < sizeof(PsCreateInfo)) {
            ps_set_error(err, "height_cpp: host PsCreateInfo too small");
            return PS_ERR;
        }
        *instance = new Height(*info);
        shape->max_rows = 1;
        shape->form = PS_FORM_REFERENCE;
        return PS_OK;
    } catch (const std::invalid_argument &e) {
        ps_set_error(err, e.what());
        return PS_ERR_PARAMS;
    } catch (const std::exception &e) {
        ps_set_error(err, e.what());
        return PS_ERR_PANIC;
    } catch (...) {
        ps_set_error(err, "height_cpp: unknown exception in create");
        return PS_ERR_PANIC;
    }
}

extern "C" PsStatus height_update(void *instance, const PsContext *ctx, PsTaskOutput *out, PsErrorBuf err) {
    try {
        return static_cast<Height *>(instance)->update(*ctx, *out, err);
    } catch (...) {
        ps_set_error(err, "height_cpp: exception in update");
        return PS_ERR_PANIC;
    }
}

extern "C" void height_destroy(void *instance) { delete static_cast<Height *>(instance); }

} // namespace

extern "C" PRIOSTACK_EXPORT const PsPluginTable priostack_plugin = {
    PS_ABI_MAJOR,
    PS_ABI_MINOR,
    sizeof(PsPluginTable),
    PS_LAYOUT_HASH,
    {reinterpret_cast<const uint8_t *>("height_cpp"), 10},
    {reinterpret_cast<const uint8_t *>("0.1.0"), 5},
    height_create,
    height_update,
    nullptr,
    height_destroy,
};
