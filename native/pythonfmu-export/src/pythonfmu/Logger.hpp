
#ifndef PYTHONFMU_LOGGER_HPP
#define PYTHONFMU_LOGGER_HPP

#include "fmi2Functions.h" // formation-fmu: fmu_sources/native_fmi's, the one copy (FMI2_HEADERS)

#include <algorithm>
#include <string>
#include <vector>

namespace pythonfmu
{

class PyLogger
{

public:
    explicit PyLogger(std::string instanceName)
        : instanceName_(std::move(instanceName))
    { }

    void setDebugLogging(bool flag, const std::vector<std::string>& categories = {})
    {
        debugLogging_ = flag;
        categories_ = categories;
    }

    // Logs a message.
    void log(fmi2Status s, const std::string& message)
    {
        log(s, "", message);
    }

    // formation-fmu: a message of status warning, discard, error or fatal always reaches
    // the host's logger, whatever loggingOn and the categories say (upstream sent nothing,
    // errors included, unless the host had set loggingOn); they switch the other messages
    // (ok, pending) only.  The native FMUs do the same (fmu_sources/native_fmi/fmi.c).
    void log(fmi2Status s, const std::string& category, const std::string& message)
    {
        const bool always = s == fmi2Warning || s == fmi2Discard || s == fmi2Error || s == fmi2Fatal;
        if (always || (debugLogging_ && (categories_.empty() ||
                std::find(categories_.begin(), categories_.end(), category) != categories_.end()))) {
            debugLog(s, category.empty() ? statusCategory(s) : category, message);
        }
    }

    // formation-fmu: the category of a message logged without one (upstream passed NULL):
    // a name of the model description's LogCategories, as pythonfmu's Fmi2Slave.log picks it.
    static std::string statusCategory(fmi2Status s)
    {
        switch (s) {
            case fmi2Warning: return "logStatusWarning";
            case fmi2Discard: return "logStatusDiscard";
            case fmi2Error: return "logStatusError";
            case fmi2Fatal: return "logStatusFatal";
            default: return "logAll";
        }
    }

    virtual ~PyLogger() = default;

private:
    bool debugLogging_{false};

protected:
    std::string instanceName_;
    std::vector<std::string> categories_;

    virtual void debugLog(fmi2Status s, const std::string& category, const std::string& message) = 0;
};

} // namespace pythonfmu

#endif // PYTHONFMU_LOGGER_HPP
